"""`aigtool batch`: many logs, configs, rules and models as jobs on Dask (docs/batch.md).

- :mod:`aigtool.batch.plan` reads PLAN.toml and expands it into jobs, each named by the
  content hash of its inputs (no Dask needed);
- :mod:`aigtool.batch.jobs` is what a worker runs for one job (build, metrics, compare) and
  the job record that ``--resume`` verifies;
- :mod:`aigtool.batch.engine` connects to or starts the Dask cluster, checks the workers and
  streams the jobs through it;
- :mod:`aigtool.batch.results` writes ``results.parquet``, ``results.csv`` and
  ``results.html``.
"""
