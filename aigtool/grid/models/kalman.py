"""elevation_mapping's per-column height filter as a cell model of the grid (name ``kalman``).

Fankhauser et al. (2014, 2018; ANYbotics ``elevation_mapping``, ``ElevationMap::add`` and
``clean``): every column (x, y) holds a height estimate h and its variance s2. A measured
point at height z with variance p2:

* no estimate yet: h = z, s2 = p2;
* Mahalanobis distance ``|z - h| / sqrt(s2)`` above the gate (2.5): if the column was updated
  within the scanning duration (1 s; "the same point cloud") a lower point is ignored and a
  higher one replaces the estimate; otherwise the point is rejected and s2 grows by the
  multi-height noise 0.003^2 (so that outliers and moved objects fade);
* otherwise the 1D Kalman fusion ``h = (s2 z + p2 h) / (s2 + p2)``, ``s2 = p2 s2 / (p2 + s2)``;
* then ``clean``: s2 below the floor 0.003^2 is raised to it, s2 above 0.03^2 resets the column
  (no estimate).

Point variance, the laser model of elevation_mapping's ``LaserSensorProcessor`` (Pomerleau et
al. 2012) in each beam's own frame: standard deviation ``min_radius`` (0.018 m) along the beam
and ``beam_constant + beam_angle * range`` (0.0015 m + 0.0006 * range) across it, projected on
z: ``p2 = min_radius^2 uz^2 + lateral^2 (1 - uz^2)`` for a beam of unit direction u. Every
ray sensor uses it; a foot contact measures its sole height with the variance floor. The robot
pose covariance term of elevation_mapping is left out (the logs carry no pose covariance), and
so is its visibility clean-up: free space is not used.

Cell record (docs/models.md): the estimate is the one cell of its column with ``occ >= 0.75``,
the cell holding h; ``occ = 0.75 + 0.25 * frac`` keeps the position of h inside that cell,
``cred = erf(res_z / (sqrt(2) s))`` (the probability that the surface lies within one height
cell of the estimate) keeps the variance; ``count`` counts the measurements fused. Every other
cell of the column stays at ``occ`` 0.5, below :attr:`ColumnKalman.occ_min`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import jit as numba  # numba.njit compiled on first use (aigtool/jit.py)
from aigtool.grid import blocks
from aigtool.grid.blocks import TIMES, alloc_block, time_index
from aigtool.grid.models._base import batch_arrays, code_digest, window_arrays

__all__ = ["ColumnKalman", "confidence_of_variance", "variance_of_confidence"]

HEIGHT_OCC = 0.75
"""Occupancy of the cell holding a column's estimate (plus a quarter of its position in it)."""


@numba.njit(cache=True)
def _erfinv(y):  # type: ignore[no-untyped-def]
    """Return x with erf(x) = y for y in [0, 1) (Winitzki's start, four Newton steps)."""
    if y <= 0.0:
        return 0.0
    a = 0.147
    ln = math.log((1.0 - y) * (1.0 + y))
    t = 2.0 / (math.pi * a) + 0.5 * ln
    x = math.sqrt(math.sqrt(t * t - ln / a) - t)
    for _ in range(4):
        x -= (math.erf(x) - y) / (1.1283791670955126 * math.exp(-x * x))
    return x


def confidence_of_variance(variance_m2: float, res_z_m: float) -> float:
    """Return ``erf(res_z / (sqrt(2) s))``: the chance that the surface is within one cell of h."""
    return math.erf(res_z_m / math.sqrt(2.0 * variance_m2))


def variance_of_confidence(cred: float, res_z_m: float) -> float:
    """Return the variance that :func:`confidence_of_variance` maps to `cred` (0 < cred < 1)."""
    x = float(_erfinv(float(cred)))
    return (res_z_m / (math.sqrt(2.0) * x)) ** 2


@numba.njit(cache=True)
def _fresh(c):  # type: ignore[no-untyped-def]
    c.t_idx = 0
    c.occ = 0.5
    c.cred = 0.0
    c.count = 0
    c.sensor_mask = 0


@numba.njit  # not cached itself: compiled into the cached kernel (digest of blocks)
def _point(st, geom, res, x, y, z, p2, t, ti, bit, prm):  # type: ignore[no-untyped-def]
    """Fuse one point into its column; return 0 when it lies outside the window, else 1.

    `t` is the batch's time, `ti` its index in the store's table of batch times.
    """
    cells, _, table, links, free, state, bgeom = st
    gate, min_var, max_var, noise, scan_ns, cred_floor = (prm[0], prm[1], prm[2], prm[3],
                                                          prm[4], prm[5])
    ox, oy, oz, nx, ny, nz = geom[0], geom[1], geom[2], geom[3], geom[4], geom[5]
    rz = res[2]
    gx = int(math.floor(x / res[0]))
    gy = int(math.floor(y / res[1]))
    gz = int(math.floor(z / rz))
    if not (ox <= gx < ox + nx and oy <= gy < oy + ny and oz <= gz < oz + nz):
        return 0
    # The column's slots, block by block in slot order; a block never touched is all fresh
    # (occ 0.5, below HEIGHT_OCC).
    sx, sy = gx % nx, gy % ny
    lx, ly, lz = bgeom[0], bgeom[1], bgeom[2]
    lbc = lx + ly + lz
    tcol = ((sx >> lx) * bgeom[4] + (sy >> ly)) * bgeom[5]
    fcol = ((sx & ((1 << lx) - 1)) << (ly + lz)) | ((sy & ((1 << ly) - 1)) << lz)
    k = -1
    kf = 0
    for kb in range(bgeom[5]):
        pb = np.int64(table[tcol + kb])
        if pb == 0:
            continue
        for iz in range(1 << lz):
            if np.float64(cells[(pb << lbc) | fcol | iz].occ) >= HEIGHT_OCC:
                k = (kb << lz) | iz
                kf = (pb << lbc) | fcol | iz
                break
        if k >= 0:
            break
    if k < 0:
        if p2 > max_var:
            return 1  # clean() would reset it at once
        had = False
        h, var, kz = z, max(p2, min_var), gz
        cnt, mask, t_upd = 0, 0, ti
    else:
        had = True
        c = cells[kf]
        kz = oz + (k - oz) % nz
        frac = min(max((np.float64(c.occ) - HEIGHT_OCC) * 4.0, 0.0), 1.0 - 1e-6)
        h = (kz + frac) * rz
        cr = np.float64(c.cred)
        if cr >= cred_floor:
            var = min_var
        else:
            xi = _erfinv(cr)
            var = (rz / (1.4142135623730951 * xi)) ** 2 if xi > 0.0 else np.inf
        cnt, mask, t_upd = np.int64(c.count), np.int64(c.sensor_mask), np.int64(c.t_idx)
        if abs(z - h) / math.sqrt(var) > gate:
            same_scan = t - state[TIMES + c.t_idx] <= scan_ns
            if same_scan and h > z:
                return 1
            if same_scan:
                h, var = z, p2
            else:
                var += noise
        else:
            h = (var * z + p2 * h) / (var + p2)
            var = p2 * var / (p2 + var)
            t_upd = ti
        if var > max_var:
            _fresh(cells[kf])
            return 1
        var = max(var, min_var)
    nz_cell = min(max(int(math.floor(h / rz)), oz), oz + nz - 1)
    if had and nz_cell != kz:
        _fresh(cells[kf])
    sz = nz_cell % nz
    pb = np.int64(table[tcol + (sz >> lz)])
    if pb == 0:  # first touch of the block
        pb = alloc_block(cells, table, links, free, state, bgeom, tcol + (sz >> lz))
    c = cells[(pb << lbc) | fcol | (sz & ((1 << lz) - 1))]
    frac = min(max(h / rz - nz_cell, 0.0), 1.0 - 1e-6)
    c.occ = HEIGHT_OCC + 0.25 * frac
    c.cred = math.erf(rz / math.sqrt(2.0 * var))
    c.count = min(cnt + 1, 65535)
    c.t_idx = t_upd
    c.sensor_mask = mask | bit
    return 1


def _make_kernel(callee_digest: int) -> Any:
    """Return the cached batch kernel, keyed on the blocks module's code (see ``_base``)."""

    @numba.njit(cache=True, nogil=True)
    def many(st, geom, res, is_foot, start, stop, origins, ends, soles, kinds,  # type: ignore[no-untyped-def]
             t_ns, stats, prm, laser, foot_var):
        _many_body(st, geom, res, is_foot, start, stop, origins, ends, soles, kinds, t_ns,
                   stats, prm, laser, foot_var)
        return 0 * callee_digest

    return many


@numba.njit
def _many_body(st, geom, res, is_foot, start, stop, origins, ends, soles, kinds,  # type: ignore[no-untyped-def]
               t_ns, stats, prm, laser, foot_var):
    min_radius, beam_constant, beam_angle = laser[0], laser[1], laser[2]
    for i in range(is_foot.shape[0]):
        bit = np.int64(1) << kinds[i]
        ti = time_index(st[0], st[5], st[6], t_ns[i])
        used = 0
        total = 0
        if is_foot[i]:
            total = 1
            used = _point(st, geom, res, soles[i, 0], soles[i, 1], soles[i, 2], foot_var,
                          t_ns[i], ti, bit, prm)
        else:
            for r in range(start[i], stop[i]):
                dx = ends[r, 0] - origins[r, 0]
                dy = ends[r, 1] - origins[r, 1]
                dz = ends[r, 2] - origins[r, 2]
                d = math.sqrt(dx * dx + dy * dy + dz * dz)
                uz2 = (dz / d) ** 2 if d > 0.0 else 1.0
                lat = beam_constant + beam_angle * d
                p2 = min_radius * min_radius * uz2 + lat * lat * (1.0 - uz2)
                total += 1
                used += _point(st, geom, res, ends[r, 0], ends[r, 1], ends[r, 2], p2,
                               t_ns[i], ti, bit, prm)
        stats[i, 0] = used
        stats[i, 1] = 0
        stats[i, 2] = total - used
    return 0


_kernel = _make_kernel(code_digest(blocks))


@dataclass
class ColumnKalman:
    """elevation_mapping's height filter (see the module docstring); metres and seconds."""

    mahalanobis_threshold: float = 2.5
    min_variance_m2: float = 0.003 ** 2
    max_variance_m2: float = 0.03 ** 2
    multi_height_noise_m2: float = 0.003 ** 2
    scanning_duration_s: float = 1.0
    min_radius_m: float = 0.018
    beam_constant_m: float = 0.0015
    beam_angle_rad: float = 0.0006
    name: str = "kalman"

    def __post_init__(self) -> None:
        if not (0.0 < self.min_variance_m2 < self.max_variance_m2 and self.mahalanobis_threshold
                > 0.0 and self.multi_height_noise_m2 >= 0.0 and self.scanning_duration_s >= 0.0
                and min(self.min_radius_m, self.beam_constant_m, self.beam_angle_rad) >= 0.0):
            raise ValueError("kalman needs 0 < min_variance < max_variance, a positive gate and "
                             "non-negative noise terms")

    occ_min = 0.7
    """Alg. 1's surface threshold: between the untouched 0.5 and the estimate cell's 0.75."""

    def params(self) -> dict[str, Any]:
        """Return the model's parameters (recorded in map.aig)."""
        return {"mahalanobis_threshold": self.mahalanobis_threshold,
                "min_variance_m2": self.min_variance_m2, "max_variance_m2": self.max_variance_m2,
                "multi_height_noise_m2": self.multi_height_noise_m2,
                "scanning_duration_s": self.scanning_duration_s,
                "min_radius_m": self.min_radius_m, "beam_constant_m": self.beam_constant_m,
                "beam_angle_rad": self.beam_angle_rad, "foot_variance_m2": self.min_variance_m2}

    def integrate(self, cells: Any, window: Any, batches: Any) -> npt.NDArray[np.int64]:
        """Return (B, 3) points fused, 0 and points outside the window (BlockStore `cells`)."""
        geom, res = window_arrays(window)
        arrays = batch_arrays(batches)
        stats = np.zeros((arrays[0].shape[0], 3), dtype=np.int64)
        if stats.shape[0] == 0:
            return stats
        is_foot, start, stop, origins, ends, soles, _, kinds, t_ns, _ = arrays
        rz = float(res[2])
        cred_floor = float(np.float32(confidence_of_variance(self.min_variance_m2, rz)))
        prm = np.array([self.mahalanobis_threshold, self.min_variance_m2, self.max_variance_m2,
                        self.multi_height_noise_m2, self.scanning_duration_s * 1e9,
                        cred_floor], dtype=np.float64)
        laser = np.array([self.min_radius_m, self.beam_constant_m, self.beam_angle_rad])
        cells.check(window)
        _kernel(cells.args(), geom, res, is_foot, start, stop, origins, ends, soles, kinds,
                t_ns, stats, prm, laser, float(self.min_variance_m2))
        return stats
