"""The simulator: a virtual LAURON III on known terrains, producing logs whose truth is known.

terrain.py   heightfields with exact height and ray queries (parcours, outdoor, flat, slope)
gait.py      speed profile, terrain-following body, tripod/wave gait with slip
sensors.py   encoders, foot forces, IMU, laser and IR ranges with noise and outliers
simulate.py  one seeded run: canonical records -> serial bytes -> the records every log carries
outputs.py   the files of a run: logs (written by aigtool.ingest.writers), survey.ply/csv,
             truth.csv, sim.json

Import the submodules directly; this package imports nothing heavy on its own.
"""
