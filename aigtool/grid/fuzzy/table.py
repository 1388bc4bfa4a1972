"""The compiled gain table: its two flat buffers, their layout, and its bytes on disk.

A :class:`GainTable` holds the two Mamdani stages tabulated by :mod:`.compiler` for the
configured sensor qualities, in two flat arrays that the numba function
:func:`~.kernel.k_gains` reads: ``fbuf`` (float64, the numbers) and ``ibuf`` (int64, a header,
the slice maps and the offsets). The layout's named constants (``H_*`` for the table header,
``S_*`` for a stage header, ``AX_*`` within an axis record) live in :mod:`.kernel`, beside the
code that reads them, so that a change of the layout is a change of the kernel's file (its numba
cache key).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.grid.cells import N_SENSOR_KINDS
from aigtool.grid.fuzzy.kernel import (
    AX_HI,
    AX_LO,
    AX_SCALE,
    AX_SIZE,
    H_COUNTS,
    H_CRED_SLICE,
    H_FORMAT,
    H_GAIN_SLICE,
    H_KINDS,
    H_SENSOR_ROWS,
    H_STAGES,
    HEAD_SIZE,
    S_AXIS,
    S_CONST,
    S_GRID,
    S_GRID_NA,
    S_GRID_NB,
    S_NA,
    S_NB,
    S_SEPARABLE,
    S_SLICES,
    S_VALUES_A,
    S_VALUES_B,
    STAGE_HEAD_SIZE,
)
from aigtool.grid.fuzzy.syntax import MAX_COUNT_ROWS, SENSOR_ROWS

__all__ = ["TABLE_FORMAT", "GainTable", "StageTable", "pack_table", "unpack_table"]

TABLE_FORMAT = 3
"""Version of the buffer layout (and of the bytes of :meth:`GainTable.to_bytes`)."""


@dataclass(frozen=True, eq=False)
class StageTable:
    """One compiled stage (k_cred over motion x neighbourhood, or k_in over k_cred x age).

    Attributes
    ----------
    separable : bool
        True: ``out = (mom0 + M_a(a) + M_b(b)) / (area0 + A_a(a) + A_b(b))`` from 1D tables
        on uniform knots; False: bilinear on a uniform 2D grid (`grid`).
    values_a, values_b : ndarray, float64, shape (slices, 2, n_a) and (slices, 2, n_b)
        (area, moment) of the region of the first / second axis at its uniform knots.
    const : ndarray, float64, shape (slices, 2)
        (area, moment) of the region that depends on neither axis.
    axis : ndarray, float64, shape (2, 3)
        (start, end, knot intervals per unit) of each axis.
    grid : ndarray, float64, shape (slices, n_a, n_b)
        Values on a uniform 2D grid (shape (0, 2, 2) if separable).
    error_estimate : float
        Largest interpolation error of the gain the compiler measured.
    """

    separable: bool
    values_a: npt.NDArray[np.float64]
    values_b: npt.NDArray[np.float64]
    const: npt.NDArray[np.float64]
    axis: npt.NDArray[np.float64]
    grid: npt.NDArray[np.float64]
    error_estimate: float


def pack_table(cred_slice: npt.NDArray[np.int64], gain_slice: npt.NDArray[np.int64],
               stages: Sequence[StageTable]) -> tuple[npt.NDArray[np.float64],
                                                      npt.NDArray[np.int64]]:
    """Return (float buffer, int buffer): the whole table in two flat arrays for k_gains.

    Two flat arrays instead of a tuple of many: numba reference-counts every array it
    unpacks from a tuple, which on a per-cell call costs more than the lookup itself.
    """
    ints: list[npt.NDArray[np.int64]] = [np.zeros(HEAD_SIZE + 2 * STAGE_HEAD_SIZE,
                                                  dtype=np.int64)]
    flts: list[npt.NDArray[np.float64]] = []
    sizes = [ints[0].size, 0]

    def put(a: npt.NDArray[Any], to_int: bool) -> int:
        k = 0 if to_int else 1
        off = sizes[k]
        arr = np.ascontiguousarray(a, dtype=np.int64 if to_int else np.float64).ravel()
        (ints if to_int else flts).append(arr)  # type: ignore[arg-type]
        sizes[k] += arr.size
        return off

    head = ints[0]
    head[H_FORMAT] = TABLE_FORMAT
    head[H_KINDS], head[H_COUNTS] = cred_slice.shape
    head[H_SENSOR_ROWS] = gain_slice.shape[2]
    head[H_CRED_SLICE] = put(cred_slice, True)
    head[H_GAIN_SLICE] = put(gain_slice, True)
    for k, st in enumerate(stages):
        base = HEAD_SIZE + k * STAGE_HEAD_SIZE
        head[H_STAGES + k] = base
        h = head[base:base + STAGE_HEAD_SIZE]  # a view: writes land in the header
        h[S_SEPARABLE] = 1 if st.separable else 0
        h[S_SLICES] = st.const.shape[0]
        h[S_NA], h[S_NB] = st.values_a.shape[2], st.values_b.shape[2]
        h[S_VALUES_A] = put(st.values_a, False)
        h[S_VALUES_B] = put(st.values_b, False)
        h[S_CONST] = put(st.const, False)
        h[S_AXIS] = put(st.axis, False)
        h[S_GRID] = put(st.grid, False)
        h[S_GRID_NA], h[S_GRID_NB] = st.grid.shape[1], st.grid.shape[2]
    return np.concatenate(flts), np.concatenate(ints)


def unpack_table(fbuf: npt.NDArray[np.float64], ibuf: npt.NDArray[np.int64]
                 ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], list[StageTable]]:
    """Return (cred_slice, gain_slice, stages) from the buffers; ValueError if inconsistent.

    Checks everything :func:`~.kernel.k_gains` relies on, so a corrupt cache file cannot make
    it read outside the buffers.
    """
    def take(buf: npt.NDArray[Any], off: int, shape: tuple[int, ...]) -> npt.NDArray[Any]:
        size = math.prod(shape)
        if off < 0 or min(shape) < 0 or off + size > len(buf):
            raise ValueError("table offset out of range")
        return buf[off:off + size].reshape(shape)

    if len(ibuf) < HEAD_SIZE + 2 * STAGE_HEAD_SIZE or ibuf[H_FORMAT] != TABLE_FORMAT:
        raise ValueError("not a gain table buffer of this version")
    kinds, counts, srows = int(ibuf[H_KINDS]), int(ibuf[H_COUNTS]), int(ibuf[H_SENSOR_ROWS])
    if kinds != N_SENSOR_KINDS or srows != SENSOR_ROWS or not 1 <= counts <= MAX_COUNT_ROWS:
        raise ValueError("unexpected table dimensions")
    cred_slice = take(ibuf, int(ibuf[H_CRED_SLICE]), (kinds, counts))
    gain_slice = take(ibuf, int(ibuf[H_GAIN_SLICE]), (kinds, counts, srows))
    stages = []
    for k, smap in enumerate((cred_slice, gain_slice)):
        base = int(ibuf[H_STAGES + k])
        if base != HEAD_SIZE + k * STAGE_HEAD_SIZE:
            raise ValueError("bad stage header offset")
        h = [int(v) for v in ibuf[base:base + STAGE_HEAD_SIZE]]
        sep, n_sl = h[S_SEPARABLE] == 1, h[S_SLICES]
        if (h[S_SEPARABLE] not in (0, 1) or n_sl < 1
                or min(h[S_NA], h[S_NB], h[S_GRID_NA], h[S_GRID_NB]) < 2):
            raise ValueError("bad stage header")
        if np.any(smap < 0) or np.any(smap >= n_sl):
            raise ValueError("slice index out of range")
        st = StageTable(sep, take(fbuf, h[S_VALUES_A], (n_sl, 2, h[S_NA])),
                        take(fbuf, h[S_VALUES_B], (n_sl, 2, h[S_NB])),
                        take(fbuf, h[S_CONST], (n_sl, 2)), take(fbuf, h[S_AXIS], (2, AX_SIZE)),
                        take(fbuf, h[S_GRID], (0 if sep else n_sl, h[S_GRID_NA], h[S_GRID_NB])),
                        0.0)
        for a in (st.values_a, st.values_b, st.const, st.axis, st.grid):
            if not np.all(np.isfinite(a)):
                raise ValueError("non-finite values")
        if (np.any(st.axis[:, AX_HI] <= st.axis[:, AX_LO])
                or np.any(st.axis[:, AX_SCALE] <= 0)):
            raise ValueError("bad axis")
        stages.append(st)
    return cred_slice, gain_slice, stages


@dataclass(frozen=True, eq=False)
class GainTable:
    """The gains k_cred and k_in tabulated from a rule set for the configured sensor qualities.

    The integer inputs (count 0..count_top, larger counts clamped; n_sensors 0..4) and the
    sensor kind select exact slices, equal slices stored once; each stage interpolates only
    over its two continuous inputs (see :class:`StageTable`). Everything lives in two flat
    arrays, `fbuf` (float64) and `ibuf` (int64), which are what :func:`k_gains` reads.

    Attributes
    ----------
    rules_sha256 : str
        SHA-256 of the rules text the table was compiled from.
    qualities : tuple of float
        Quality of each sensor kind (index = ``SENSOR_*``), length ``N_SENSOR_KINDS``.
    fbuf, ibuf : ndarray
        The packed table (layout: :func:`pack_table`).
    error_estimate : tuple of float
        Largest interpolation error the compiler measured at midpoints, for (k_cred, k_in).
    """

    rules_sha256: str
    qualities: tuple[float, ...]
    fbuf: npt.NDArray[np.float64]
    ibuf: npt.NDArray[np.int64]
    error_estimate: tuple[float, float]

    @property
    def kernel_args(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Return the arguments to pass unchanged as ``args`` into :func:`k_gains`."""
        return (self.fbuf, self.ibuf)

    @property
    def nbytes(self) -> int:
        """Return the size of the table in bytes."""
        return int(self.fbuf.nbytes + self.ibuf.nbytes)

    def stages(self) -> list[StageTable]:
        """Return the two stages (k_cred, k_in) as structured views of the buffers."""
        return unpack_table(self.fbuf, self.ibuf)[2]

    def to_bytes(self) -> bytes:
        """Return the table as deterministic bytes: a JSON header line, then both buffers."""
        payload = (np.ascontiguousarray(self.fbuf, dtype="<f8").tobytes()
                   + np.ascontiguousarray(self.ibuf, dtype="<i8").tobytes())
        head = {"format": TABLE_FORMAT, "rules_sha256": self.rules_sha256,
                "qualities": list(self.qualities), "error_estimate": list(self.error_estimate),
                "fbuf": len(self.fbuf), "ibuf": len(self.ibuf),
                "payload_sha256": hashlib.sha256(payload).hexdigest()}
        return json.dumps(head, sort_keys=True, separators=(",", ":")).encode() + b"\n" + payload

    @classmethod
    def from_bytes(cls, data: bytes) -> GainTable:
        """Return the table encoded by :meth:`to_bytes`; ValueError if `data` is not one."""
        nl = data.find(b"\n")
        if nl < 0:
            raise ValueError("no header line")
        try:
            head = json.loads(data[:nl])
            if head["format"] != TABLE_FORMAT:
                raise ValueError(f"format {head['format']}, expected {TABLE_FORMAT}")
            nf, ni = int(head["fbuf"]), int(head["ibuf"])
            if nf < 0 or ni < 0 or len(data) != nl + 1 + 8 * (nf + ni):
                raise ValueError("wrong payload length")
            if hashlib.sha256(data[nl + 1:]).hexdigest() != head["payload_sha256"]:
                raise ValueError("payload checksum mismatch")
            fbuf = np.frombuffer(data, dtype="<f8", count=nf, offset=nl + 1).astype(np.float64)
            ibuf = np.frombuffer(data, dtype="<i8", count=ni,
                                 offset=nl + 1 + 8 * nf).astype(np.int64)
            table = cls(str(head["rules_sha256"]), tuple(float(q) for q in head["qualities"]),
                        fbuf, ibuf, (float(head["error_estimate"][0]),
                                     float(head["error_estimate"][1])))
        except (KeyError, TypeError, IndexError, json.JSONDecodeError,
                UnicodeDecodeError) as exc:
            raise ValueError(f"bad gain table: {exc}") from None
        if len(table.qualities) != N_SENSOR_KINDS:
            raise ValueError("bad qualities")
        unpack_table(fbuf, ibuf)
        return table
