"""The compiler of the gain table: the Mamdani stages tabulated for the kernel.

:func:`compile_gain_table` evaluates both stages of a :class:`~.syntax.RuleSet` with the
vectorised Mamdani system (:mod:`.mamdani`) into a :class:`~.table.GainTable`: one slice per
distinct (sensor quality, count[, n_sensors]) membership pattern, and over the two continuous
inputs of each stage either exact 1D curves (a *separable* stage, the default rules: area and
moment of the output split into a part per input) or a bilinear 2D grid (other rules). Compiled
tables are kept in memory per (rules, qualities); :mod:`aigtool.rules` adds a disk cache.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from aigtool.grid.cells import N_SENSOR_KINDS
from aigtool.grid.fuzzy.mamdani import memberships, stage_eval, stage_integrals
from aigtool.grid.fuzzy.syntax import SENSOR_ROWS, RuleSet, cond_vars
from aigtool.grid.fuzzy.table import GainTable, StageTable, pack_table

__all__ = ["TABLE_TOLERANCE", "TABLE_TOLERANCE_UNIFORM", "TENSOR_KNOTS", "cached_table",
           "compile_gain_table", "forget_tables", "remember_table", "separable_regions"]

#: Interpolation error (in the gain) the separable table refines every 1D knot interval to,
#: at its midpoint, against the exact Mamdani evaluation.
TABLE_TOLERANCE = 2.0e-5
#: Knots per axis of the 2D fallback table (rules that are not separable, see below).
TENSOR_KNOTS = 65
#: Error (in the gain) the uniform resampling of the exact 1D curves may add at their knots.
TABLE_TOLERANCE_UNIFORM = 4e-4
_UNIFORM_MAX = 8193
_MIN_WIDTH = 1e-9  # relative to the axis span: narrower intervals are not split further
_STAGES = (("k_cred", ("motion", "neighbourhood")), ("k_in", ("k_cred", "age")))


def separable_regions(rules: RuleSet, output: str, axes: tuple[str, str]
                      ) -> npt.NDArray[np.int64] | None:
    """Return the region (0: axes[0], 1: axes[1], 2: neither) of each output universe interval.

    A stage is *separable* when no rule uses both continuous inputs and no universe interval
    of the output has non-zero terms driven by both. Its area and first moment then split
    exactly into a part depending only on axes[0], one only on axes[1] and a constant, and
    the table stores them as 1D functions. Returns None if the stage is not separable.
    """
    var = rules.variables[output]
    names = list(var.terms)
    drivers: dict[str, set[str]] = {t: set() for t in names}
    for r in rules.stage_rules(output):
        cont = {v for v, _ in cond_vars(r.cond) if v in axes}
        if len(cont) > 1:
            return None
        drivers[r.term] |= cont
    mfs = np.stack([var.terms[t].values for t in names])
    nz = (mfs[:, :-1] > 0) | (mfs[:, 1:] > 0)  # (T, n-1)
    region = np.full(nz.shape[1], 2, dtype=np.int64)
    for i in range(nz.shape[1]):
        used = set().union(*(drivers[names[j]] for j in np.flatnonzero(nz[:, i])))
        if len(used) > 1:
            return None
        if used:
            region[i] = axes.index(used.pop())
    return region


_TABLE_CACHE: dict[tuple[str, tuple[float, ...]], GainTable] = {}


def _mu_key(rules: RuleSet, names: Sequence[str], values: Sequence[float]) -> bytes:
    parts = [np.array([float(m[0]) for m in
                       memberships(rules.variables[name], np.array([val])).values()])
             for name, val in zip(names, values, strict=True)]
    return np.concatenate(parts).tobytes() if parts else b""


def _slices(rules: RuleSet, output: str, combos: list[dict[str, float]]
            ) -> tuple[list[dict[str, float]], list[int]]:
    """Return (one representative per distinct slice, slice index of each combo).

    A stage depends on its discrete inputs only through their memberships, so combos with
    equal memberships of the variables the stage's rules use share one slice.
    """
    used = {v for r in rules.stage_rules(output) for v, _ in cond_vars(r.cond)}
    names = [n for n in ("quality", "count", "sensors") if n in used and n in combos[0]]
    first: dict[bytes, int] = {}
    reps: list[dict[str, float]] = []
    index = []
    for combo in combos:
        k = _mu_key(rules, names, [combo[n] for n in names])
        if k not in first:
            first[k] = len(reps)
            reps.append(combo)
        index.append(first[k])
    return reps, index


def _inputs(fixed: list[dict[str, float]], which: npt.NDArray[np.int64],
            extra: dict[str, npt.NDArray[np.float64]]) -> dict[str, npt.NDArray[np.float64]]:
    out = {name: np.array([fixed[s][name] for s in which]) for name in fixed[0]}
    out.update(extra)
    return out


def _separable_stage(rules: RuleSet, output: str, axes: tuple[str, str],
                     fixed: list[dict[str, float]], region: npt.NDArray[np.int64]
                     ) -> StageTable:
    """Return the 1D tables of a separable stage, refined adaptively per slice and axis.

    The knots start at the axis variable's universe points (where its membership functions
    bend) and an interval is halved while linear interpolation at its midpoint misses the
    exact (area, moment) by more than TABLE_TOLERANCE times the slice's smallest total area,
    which bounds the error of the gain itself.
    """
    n_sl = len(fixed)
    lo = [float(rules.variables[a].universe[0]) for a in axes]
    hi = [float(rules.variables[a].universe[-1]) for a in axes]
    every = np.arange(n_sl)

    def eval_axis(ax: int, which: npt.NDArray[np.int64], x: npt.NDArray[np.float64]
                  ) -> npt.NDArray[np.float64]:
        # (area, moment) of axis ax's region, shape (P, 2); the other axis does not matter
        other = np.full(len(x), lo[1 - ax])
        xa, xb = (x, other) if ax == 0 else (other, x)
        area, mom = stage_integrals(rules, output,
                                    _inputs(fixed, which, {axes[0]: xa, axes[1]: xb}),
                                    region, 3)
        return np.stack([area[:, ax], mom[:, ax]], axis=1)

    area, mom = stage_integrals(rules, output, _inputs(fixed, every, {
        axes[0]: np.full(n_sl, lo[0]), axes[1]: np.full(n_sl, lo[1])}), region, 3)
    const = np.stack([area[:, 2], mom[:, 2]], axis=1)
    points: list[list[dict[float, npt.NDArray[np.float64]]]] = []
    for ax in range(2):
        u = rules.variables[axes[ax]].universe
        vals = eval_axis(ax, np.repeat(every, len(u)), np.tile(u, n_sl)).reshape(n_sl, len(u), 2)
        points.append([{float(x): vals[s, i] for i, x in enumerate(u)} for s in range(n_sl)])
    # the gain is (M0 + Ma + Mb) / (A0 + Aa + Ab): errors in A and M count divided by the
    # smallest total area of the slice
    floor = const[:, 0] + np.array([sum(min(v[0] for v in points[ax][s].values())
                                        for ax in range(2)) for s in range(n_sl)])
    floor = np.maximum(floor, 1e-12)
    err = 0.0
    for ax in range(2):
        err = max(err, _refine(lambda which, x, ax=ax: eval_axis(ax, which, x), points[ax],
                               hi[ax] - lo[ax], floor))
    values = []
    sizes = []
    resample_err = 0.0
    for ax in range(2):
        tab, n, worst = _resample(points[ax], lo[ax], hi[ax],
                                  len(rules.variables[axes[ax]].universe), floor)
        resample_err += worst  # the two axes' errors add up in the gain
        values.append(tab)
        sizes.append(n)
    axis = np.array([[lo[a], hi[a], (sizes[a] - 1) / (hi[a] - lo[a])] for a in range(2)])
    return StageTable(True, values[0], values[1], const, axis, np.zeros((0, 2, 2)),
                      err + resample_err)


def _refine(eval_axis: Callable[[npt.NDArray[np.int64], npt.NDArray[np.float64]],
                                npt.NDArray[np.float64]],
            points: list[dict[float, npt.NDArray[np.float64]]], span: float,
            floor: npt.NDArray[np.float64]) -> float:
    """Return the largest midpoint error left after halving one axis' knot intervals.

    `points[s]` maps the knots of slice s to the exact (area, moment) there and gains the
    midpoints of every interval split, in place.
    """
    err = 0.0
    pending = []
    for s in range(len(points)):
        xs = sorted(points[s])
        pending += [(s, xs[i], xs[i + 1]) for i in range(len(xs) - 1)]
    while pending:
        ps = np.array([p[0] for p in pending])
        left = np.array([p[1] for p in pending])
        right = np.array([p[2] for p in pending])
        mid = (left + right) / 2
        got = eval_axis(ps, mid)
        vl = np.array([points[s][x] for s, x, _ in pending])
        vr = np.array([points[s][x] for s, _, x in pending])
        e = np.abs(got - (vl + vr) / 2).sum(axis=1) / floor[ps]
        split = (e > TABLE_TOLERANCE) & (right - left > _MIN_WIDTH * span)
        if np.any(~split):
            err = max(err, float(e[~split].max()))
        nxt = []
        for k in np.flatnonzero(split):
            s, x0, x1 = pending[k]
            xm = float(mid[k])
            points[s][xm] = got[k]
            nxt += [(s, x0, xm), (s, xm, x1)]
        pending = nxt
    return err


def _resample(points: list[dict[float, npt.NDArray[np.float64]]], lo: float, hi: float,
              n: int, floor: npt.NDArray[np.float64]
              ) -> tuple[npt.NDArray[np.float64], int, float]:
    """Return (table (S, 2, n), n, error) of one axis' exact curves on uniform knots.

    The knots start as the universe's `n` points (where the membership functions bend, the
    strongest kinks) and each interval is halved until the curves are matched within
    TABLE_TOLERANCE_UNIFORM at their own knots, where the other kinks are. The hot path then
    needs no search.
    """
    curves = []
    for s in range(len(points)):
        kx = np.array(sorted(points[s]), dtype=np.float64)
        curves.append((kx, np.array([points[s][x] for x in kx])))
    while True:
        grid = np.linspace(lo, hi, n)
        tab = np.stack([np.stack([np.interp(grid, kx, v[:, q]) for q in range(2)])
                        for kx, v in curves])  # (S, 2, n)
        worst = 0.0
        for s, (kx, v) in enumerate(curves):
            back = np.stack([np.interp(kx, grid, tab[s, q]) for q in range(2)], axis=1)
            worst = max(worst, float(np.abs(back - v).sum(axis=1).max() / floor[s]))
        if worst <= TABLE_TOLERANCE_UNIFORM or 2 * n - 1 > _UNIFORM_MAX:
            return tab, n, worst
        n = 2 * n - 1


def _grid_stage(rules: RuleSet, output: str, axes: tuple[str, str],
                fixed: list[dict[str, float]]) -> StageTable:
    """Return a uniform 2D table of a stage that is not separable (approximate)."""
    n_sl = len(fixed)
    xs = [np.linspace(rules.variables[a].universe[0], rules.variables[a].universe[-1],
                      TENSOR_KNOTS) for a in axes]
    mids = [(x[:-1] + x[1:]) / 2 for x in xs]

    def table(xa: npt.NDArray[np.float64], xb: npt.NDArray[np.float64]
              ) -> npt.NDArray[np.float64]:
        A, B = np.meshgrid(xa, xb, indexing="ij")
        which = np.repeat(np.arange(n_sl), A.size)
        inputs = _inputs(fixed, which, {axes[0]: np.tile(A.ravel(), n_sl),
                                        axes[1]: np.tile(B.ravel(), n_sl)})
        return stage_eval(rules, output, inputs).reshape(n_sl, len(xa), len(xb))

    grid = table(xs[0], xs[1])
    centre = table(mids[0], mids[1])
    pred = (grid[:, :-1, :-1] + grid[:, 1:, :-1] + grid[:, :-1, 1:] + grid[:, 1:, 1:]) / 4
    err = float(np.abs(centre - pred).max())
    axis = np.array([[x[0], x[-1], (len(x) - 1) / (x[-1] - x[0])] for x in xs])
    return StageTable(False, np.zeros((n_sl, 2, 2)), np.zeros((n_sl, 2, 2)),
                      np.zeros((n_sl, 2)), axis, grid, err)


def compile_gain_table(rules: RuleSet, qualities: Sequence[float]) -> GainTable:
    """Return the gain table of `rules` for the sensor `qualities` (cached in memory).

    Parameters
    ----------
    rules : RuleSet
        Parsed rules.
    qualities : sequence of float, length N_SENSOR_KINDS
        ``qualities[kind]``: configured quality of sensor kind ``kind`` (laser, IR, foot,
        scanner), in [0, 1].

    Returns
    -------
    GainTable
        Deterministic: the same rules and qualities give the same bytes.

    Raises
    ------
    ConfigError
        If no rule gives an output a non-zero membership somewhere on the table.
    """
    qual = tuple(float(q) for q in qualities)
    if len(qual) != N_SENSOR_KINDS:
        raise ValueError(f"qualities: expected {N_SENSOR_KINDS} values (laser, ir, foot, "
                         f"scanner), got {len(qual)}")
    if not all(0.0 <= q <= 1.0 for q in qual):
        raise ValueError(f"qualities: expected values in [0, 1], got {qual}")
    key = (rules.sha256, qual)
    hit = _TABLE_CACHE.get(key)
    if hit is not None:
        return hit
    n_count = int(math.ceil(rules.variables["count"].hi)) + 1
    combos = {
        "k_cred": [{"quality": q, "count": float(c)} for q in qual for c in range(n_count)],
        "k_in": [{"quality": q, "count": float(c), "sensors": float(s)}
                 for q in qual for c in range(n_count) for s in range(SENSOR_ROWS)]}
    stages = []
    maps = []
    for output, axes in _STAGES:
        reps, index = _slices(rules, output, combos[output])
        region = separable_regions(rules, output, axes)
        if region is not None:
            stages.append(_separable_stage(rules, output, axes, reps, region))
        else:
            stages.append(_grid_stage(rules, output, axes, reps))
        maps.append(np.array(index, dtype=np.int64))
    fbuf, ibuf = pack_table(maps[0].reshape(N_SENSOR_KINDS, n_count),
                            maps[1].reshape(N_SENSOR_KINDS, n_count, SENSOR_ROWS), stages)
    table = GainTable(rules.sha256, qual, fbuf, ibuf,
                      (stages[0].error_estimate, stages[1].error_estimate))
    _TABLE_CACHE[key] = table
    return table


def remember_table(table: GainTable) -> None:
    """Put `table` (e.g. read from a disk cache) into the in-memory cache of compiled tables."""
    _TABLE_CACHE[(table.rules_sha256, table.qualities)] = table


def cached_table(rules: RuleSet, qualities: Sequence[float]) -> GainTable | None:
    """Return the in-memory compiled table for (rules, qualities), or None."""
    return _TABLE_CACHE.get((rules.sha256, tuple(float(q) for q in qualities)))


def forget_tables() -> None:
    """Empty the in-memory cache of compiled tables (the next compile starts afresh)."""
    _TABLE_CACHE.clear()
