"""The accepted frames of a serial capture as columns: one Rows per frame type and record kind.

:func:`build_table` gives the records :func:`aigtool.ingest.serial.decode._build_records`
gives, in the same order, as a :class:`~aigtool.ingest.table.RecordTable` whose parts are
:class:`~aigtool.ingest.table.Rows` (one array per field): the capture reader's path, where the
order, the account and the pipeline's split take the arrays without making a record per row
(docs/pipeline.md, "Records as columns"). A live stream keeps the list of records.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from aigtool.config import LEG_NAMES
from aigtool.ingest.records import Record, ScanRequest
from aigtool.ingest.serial.wire import (
    ACCEL_LSB_MPS2,
    EXPECTED_LEN,
    FORCE_LSB_N,
    FRAME_SOURCES,
    GYRO_LSB_RPS,
    HEAD_JOINT_NAMES,
    HEADER_SIZE,
    IMU_FRAME_ID,
    JOINT_LSB_RAD,
    JOINT_NAMES,
    POSITION_LSB_M,
    RANGE_DTYPE,
    RANGE_FRAME_IDS,
    RECORDS_PER_FRAME,
    SCAN_DTYPE,
    FrameType,
)
from aigtool.ingest.table import FootRows, ImuRows, JointRows, RangeRows, RecordTable

__all__ = ["build_table"]


def _readonly(a: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
    a.flags.writeable = False
    return a


def build_table(data: bytes, positions: list[int], types: list[int]) -> RecordTable:
    """Return the records of the accepted frames at `positions` (types `types`) as a table.

    The records, in stream order, are those of ``_build_records``: the same values, the same
    read-only rows (a foot frame's six forces are rows of one (k, 6, 3) array).
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    pos = np.asarray(positions, dtype=np.int64)
    typ = np.asarray(types, dtype=np.int64)
    per_frame = RECORDS_PER_FRAME[typ]
    first = np.cumsum(per_frame) - per_frame  # each frame's first record in stream order
    t_all = sliding_window_view(buf, 8)[pos + 6].view("<i8").ravel()
    parts: list[Sequence[Record]] = []
    places: list[np.ndarray] = []  # type: ignore[type-arg]
    for ftype in sorted(set(types)):
        sel = typ == ftype
        t = np.ascontiguousarray(t_all[sel])
        slots = first[sel]
        raw = sliding_window_view(buf, EXPECTED_LEN[ftype])[pos[sel] + HEADER_SIZE]
        source = FRAME_SOURCES[FrameType(ftype)]
        if ftype == FrameType.ENCODERS:
            parts.append(JointRows(t, JOINT_NAMES, _readonly(raw.view("<i4") * JOINT_LSB_RAD),
                                   source))
            places.append(slots)
        elif ftype == FrameType.FEET:
            force = _readonly(raw.view("<i4").reshape(-1, 6, 3) * FORCE_LSB_N)
            for j, leg in enumerate(LEG_NAMES):
                parts.append(FootRows(t, leg, force[:, j], source))
                places.append(slots + j)
        elif ftype in (FrameType.LASER, FrameType.IR):
            f = raw.view(RANGE_DTYPE).ravel()
            angles = _readonly(np.stack([f["pan"], f["tilt"]], axis=1) * JOINT_LSB_RAD)
            parts.append(JointRows(t, HEAD_JOINT_NAMES, angles, source))
            places.append(slots)
            values = np.stack([f["fov"], f["min"], f["max"], f["range"]], axis=1)
            parts.append(RangeRows(t, source, RANGE_FRAME_IDS[source], _readonly(values),
                                   source))
            places.append(slots + 1)
        elif ftype == FrameType.IMU:
            counts = raw.view("<i4")
            parts.append(ImuRows(t, IMU_FRAME_ID, _readonly(counts[:, :3] * GYRO_LSB_RPS),
                                 _readonly(counts[:, 3:] * ACCEL_LSB_MPS2), source))
            places.append(slots)
        else:  # FrameType.SCAN_REQUEST, the only other type the framing walk accepts
            f = raw.view(SCAN_DTYPE).ravel()
            center = _readonly(np.stack([f["x"], f["y"]], axis=1) * POSITION_LSB_M)
            size = (f["size"] * POSITION_LSB_M).tolist()
            parts.append([ScanRequest(ti, c, sz, source)
                          for ti, c, sz in zip(t.tolist(), center, size, strict=True)])
            places.append(slots)
    at = np.concatenate(places)
    return RecordTable(parts).take(np.argsort(at, kind="stable"))
