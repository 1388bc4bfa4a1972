"""One segment of records on its way to the grid: columns, measurements, batches.

The pipeline (:class:`aigtool.pipeline.Pipeline`) feeds records in chunks; a chunk is cut into
segments at the transforms that change the TF tree. A segment's records are split into one
column collector per record kind (:mod:`aigtool.chunk.columns`); the body pose comes from
:class:`aigtool.robot.posestate.PoseState`; the measurements become grid batches, counted per
sensor (:mod:`aigtool.chunk.measure`), in record order (:mod:`aigtool.chunk.batches`).
"""

from __future__ import annotations

from aigtool.chunk.batches import Batches
from aigtool.chunk.columns import HEAD_FRAMES, SegmentColumns, Splitter
from aigtool.chunk.measure import LiftOff, Measurements, SensorCounts

__all__ = ["HEAD_FRAMES", "Batches", "LiftOff", "Measurements", "SegmentColumns",
           "SensorCounts", "Splitter"]
