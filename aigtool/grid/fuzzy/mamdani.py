"""The Mamdani system of the fuzzy gains: vectorised in numpy, and scikit-fuzzy's as reference.

Two stages, as in the paper's Fig. 1: ``k_cred`` from (quality, motion, neighbourhood, count),
then ``k_in`` from (k_cred, quality, count, age, sensors). :func:`evaluate` computes them for
arrays of crisp inputs exactly as ``skfuzzy.control`` does (skfuzzy's sampled membership
functions, min for AND, max aggregation, skfuzzy's upsampled centroid), equal to it up to
rounding; :func:`direct_gains` runs ``skfuzzy.control`` itself (slow, the reference). The table
compiler (:mod:`.compiler`) builds the kernel's table with :func:`stage_integrals`.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.grid.fuzzy.syntax import (
    OUTPUTS,
    STAGE1_INPUTS,
    STAGE2_INPUTS,
    Cond,
    RuleSet,
    Variable,
    cond_vars,
    rule_error,
)

__all__ = ["direct_gains", "evaluate", "memberships", "stage_eval", "stage_integrals"]


def memberships(var: Variable, x: npt.NDArray[np.float64]) -> dict[str, npt.NDArray[np.float64]]:
    """Return each term's membership of the crisp values `x`, as skfuzzy.control computes it."""
    # skfuzzy.control clips crisp inputs to the universe, then interpolates the sampled mf.
    xc = np.clip(x, var.universe[0], var.universe[-1])
    return {name: np.interp(xc, var.universe, t.values, left=0.0, right=0.0)
            for name, t in var.terms.items()}


def _firing(cond: Cond, mu: dict[str, dict[str, npt.NDArray[np.float64]]]
            ) -> npt.NDArray[np.float64]:
    kind = cond[0]
    if kind == "is":
        return mu[cond[1]][cond[2]]
    if kind == "not":
        return 1.0 - _firing(cond[1], mu)
    a, b = _firing(cond[1], mu), _firing(cond[2], mu)
    return np.fmin(a, b) if kind == "and" else np.fmax(a, b)


class _Defuzzifier:
    """Centroid of the max-aggregated, min-clipped output terms, exactly as skfuzzy.control.

    skfuzzy.control (``CrispValueCalculator.find_memberships`` and ``defuzz.centroid``)
    upsamples the output universe with the points where each fired term's sampled mf crosses
    its cut level, evaluates max_j min(cut_j, mf_j) at every point of that union and integrates
    the piecewise linear curve through them exactly. Here the universe part is a matrix
    product, and the few crossing points of each row are merged in by local corrections of the
    universe intervals they fall into, so nothing of size rows x universe is ever sorted.
    """

    def __init__(self, var: Variable) -> None:
        x = var.universe
        self.x = x
        self.mfs = np.stack([t.values for t in var.terms.values()])  # (T, n)
        n = len(x)
        dx = np.diff(x)
        self.peak_first = np.argmax(self.mfs, axis=1)
        self.peak_last = n - 1 - np.argmax(self.mfs[:, ::-1], axis=1)
        self.mf_max = self.mfs.max(axis=1)
        # columns where a term can be non-zero, widened by one so its zero neighbours count
        self.support = []
        for mf in self.mfs:
            nz = np.flatnonzero(mf > 0)
            self.support.append(slice(max(int(nz[0]) - 1, 0), min(int(nz[-1]) + 2, n)))
        # slope of every term on every universe interval, for values at the crossing points
        self.slope = np.diff(self.mfs, axis=1) / dx  # (T, n-1)

    def _crossings(self, j: int, cut: npt.NDArray[np.float64]
                   ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64],
                              npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """Return (x_rise, seg_rise, x_fall, seg_fall) of term j at levels `cut` (NaN: none).

        As skfuzzy's ``_interp_universe_fast``: the universe intervals where ``mf >= cut``
        changes, with the crossing abscissa interpolated linearly in that interval.
        """
        x, mf = self.x, self.mfs[j]
        n = len(x)
        p, q = int(self.peak_first[j]), int(self.peak_last[j])
        # skfuzzy's zero cut only adds universe points again: nothing to merge
        valid = (cut > 0) & (cut <= self.mf_max[j])
        first = np.searchsorted(mf[:p + 1], cut, side="left")  # first index with mf >= cut
        last = q + np.searchsorted(-mf[q:], -cut, side="right") - 1  # last index with mf >= cut
        out = []
        for seg, ok in ((first - 1, valid & (first >= 1)), (last, valid & (last <= n - 2))):
            ii = np.where(ok, seg, 0)
            with np.errstate(invalid="ignore", divide="ignore"):
                xc = x[ii] + (cut - mf[ii]) * (x[ii + 1] - x[ii]) / (mf[ii + 1] - mf[ii])
            out.append(np.where(ok, xc, np.nan))
            out.append(ii)
        return out[0], out[1], out[2], out[3]

    def integrals(self, cuts: npt.NDArray[np.float64], used: npt.NDArray[np.bool_],
                  region: npt.NDArray[np.int64] | None = None, n_regions: int = 1
                  ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Return (area, moment) of the aggregated output, each of shape (M, n_regions).

        `cuts` (M, T): cut level of each term; ``used[j]``: term j is some rule's consequent.
        `region` (n-1,) assigns each universe interval to a region (default: all to 0); the
        centroid is ``moment.sum(1) / area.sum(1)``.
        """
        x = self.x
        m_rows = cuts.shape[0]
        if region is None:
            region = np.zeros(len(x) - 1, dtype=np.int64)
        dx = np.diff(x)
        # area and first moment of the piecewise linear curve through (x_i, F_i) are linear in
        # F: per region, weights of each universe point
        w_area = np.zeros((len(x), n_regions))
        w_mom = np.zeros((len(x), n_regions))
        for r in range(n_regions):
            sel = region == r
            np.add.at(w_area[:, r], np.flatnonzero(sel), dx[sel] / 2)
            np.add.at(w_area[:, r], np.flatnonzero(sel) + 1, dx[sel] / 2)
            np.add.at(w_mom[:, r], np.flatnonzero(sel), (dx * (2 * x[:-1] + x[1:]) / 6)[sel])
            np.add.at(w_mom[:, r], np.flatnonzero(sel) + 1, (dx * (x[:-1] + 2 * x[1:]) / 6)[sel])
        terms = [j for j in range(len(self.mfs)) if used[j]]
        F = np.zeros((m_rows, len(x)))
        for j in terms:
            sl = self.support[j]
            np.maximum(F[:, sl], np.minimum(cuts[:, j:j + 1], self.mfs[j, sl]), out=F[:, sl])
        area = F @ w_area
        mom = F @ w_mom
        xs, segs = [], []
        for j in terms:
            xr, sr, xf, sf = self._crossings(j, cuts[:, j])
            xs += [xr, xf]
            segs += [sr, sf]
        if not xs:
            return area, mom
        cx = np.stack(xs, axis=1)
        cs = np.stack(segs, axis=1)
        order = np.argsort(np.where(np.isnan(cx), np.inf, cx), axis=1, kind="stable")
        cx = np.take_along_axis(cx, order, axis=1)
        cs = np.take_along_axis(cs, order, axis=1)
        valid = ~np.isnan(cx)
        cx = np.where(valid, cx, x[cs])
        # the aggregated curve at the crossing points (skfuzzy: interp_membership on the
        # universe), each term interpolated inside the interval the point lies in
        x0 = x[cs]
        fc = np.zeros_like(cx)
        for j in terms:
            mfj = self.mfs[j][cs] + (cx - x0) * self.slope[j][cs]
            np.maximum(fc, np.minimum(cuts[:, j:j + 1], mfj), out=fc)
        rows = np.arange(m_rows)[:, None]
        xa, xb = x0, x[cs + 1]
        fa, fb = F[rows, cs], F[rows, cs + 1]
        false_col = np.zeros((m_rows, 1), bool)
        same_prev = np.concatenate(
            [false_col, valid[:, :-1] & valid[:, 1:] & (cs[:, :-1] == cs[:, 1:])], axis=1)
        same_next = np.concatenate([same_prev[:, 1:], false_col], axis=1)
        start = valid & ~same_prev
        end = valid & ~same_next
        mid = valid & same_prev
        cprev = np.concatenate([cx[:, :1], cx[:, :-1]], axis=1)
        fprev = np.concatenate([fc[:, :1], fc[:, :-1]], axis=1)

        def trap(x1: Any, f1: Any, x2: Any, f2: Any) -> tuple[Any, Any]:
            w = x2 - x1
            return w * (f1 + f2) / 2, w * (f1 * (2 * x1 + x2) + f2 * (x1 + 2 * x2)) / 6

        # an interval holding crossings: replace its trapezoid by the polyline through them
        a_full, m_full = trap(xa, fa, xb, fb)
        a_head, m_head = trap(xa, fa, cx, fc)
        a_tail, m_tail = trap(cx, fc, xb, fb)
        a_mid, m_mid = trap(cprev, fprev, cx, fc)
        da = (np.where(start, a_head - a_full, 0.0) + np.where(mid, a_mid, 0.0)
              + np.where(end, a_tail, 0.0))
        dm = (np.where(start, m_head - m_full, 0.0) + np.where(mid, m_mid, 0.0)
              + np.where(end, m_tail, 0.0))
        reg = region[cs]
        for r in range(n_regions):
            sel = reg == r
            area[:, r] += np.where(sel, da, 0.0).sum(axis=1)
            mom[:, r] += np.where(sel, dm, 0.0).sum(axis=1)
        return area, mom


def _stage_cuts(rules: RuleSet, output: str, inputs: dict[str, npt.NDArray[np.float64]]
                ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Return (cuts (M, T), used (T,)): each output term's accumulated activation."""
    var = rules.variables[output]
    tidx = {name: j for j, name in enumerate(var.terms)}
    used = np.zeros(len(tidx), bool)
    m_rows = len(next(iter(inputs.values())))
    mu = {name: memberships(rules.variables[name], x) for name, x in inputs.items()}
    cuts = np.zeros((m_rows, len(tidx)))
    for r in rules.stage_rules(output):
        j = tidx[r.term]
        used[j] = True
        cuts[:, j] = np.fmax(cuts[:, j], _firing(r.cond, mu) * r.weight)
    return cuts, used


def _defuzzifier(rules: RuleSet, output: str) -> _Defuzzifier:
    d = rules.evaluators.get(("defuzz", output))
    if d is None:
        d = _Defuzzifier(rules.variables[output])
        rules.evaluators[("defuzz", output)] = d
    return d


def stage_integrals(rules: RuleSet, output: str, inputs: dict[str, npt.NDArray[np.float64]],
                     region: npt.NDArray[np.int64] | None = None, n_regions: int = 1,
                     chunk: int = 2048) -> tuple[npt.NDArray[np.float64],
                                                 npt.NDArray[np.float64]]:
    """Return (area, moment), shape (M, n_regions), of `output` for crisp input arrays (M,).

    Raises ConfigError where no rule gives the output a non-zero membership.
    """
    defuzz = _defuzzifier(rules, output)
    m_total = len(next(iter(inputs.values())))
    area = np.empty((m_total, n_regions))
    mom = np.empty((m_total, n_regions))
    for s in range(0, m_total, chunk):
        sl = slice(s, min(s + chunk, m_total))
        cuts, used = _stage_cuts(rules, output, {k: v[sl] for k, v in inputs.items()})
        area[sl], mom[sl] = defuzz.integrals(cuts, used, region, n_regions)
    total = area.sum(axis=1)
    if np.any(total <= 0):
        m = int(np.argmax(total <= 0))
        where = ", ".join(f"{k}={float(v[m]):g}" for k, v in inputs.items())
        raise rule_error(rules.source, rules.variables[output].line,
                         f"no rule gives '{output}' a non-zero membership at {where}")
    return area, mom


def stage_eval(rules: RuleSet, output: str, inputs: dict[str, npt.NDArray[np.float64]]
                ) -> npt.NDArray[np.float64]:
    """Return the defuzzified (centroid) `output` for crisp input arrays (all of shape (M,))."""
    area, mom = stage_integrals(rules, output, inputs)
    return mom[:, 0] / area[:, 0]


def evaluate(rules: RuleSet, quality: npt.ArrayLike, motion: npt.ArrayLike,
             neigh: npt.ArrayLike, count: npt.ArrayLike, age_ms: npt.ArrayLike,
             n_sensors: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Return (k_cred, k_in) arrays evaluated by the vectorised Mamdani system (no table).

    All inputs broadcast to one shape; the result is float64 of that shape. Equal to
    :func:`direct_gains` up to rounding (about 1e-12).
    """
    arrs = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in
                                 (quality, motion, neigh, count, age_ms, n_sensors)))
    shape = arrs[0].shape
    q, m, n, c, a, s = (x.ravel() for x in arrs)
    k_cred = stage_eval(rules, "k_cred", {"quality": q, "motion": m, "neighbourhood": n,
                                           "count": c})
    k_in = stage_eval(rules, "k_in", {"k_cred": k_cred, "quality": q, "count": c, "age": a,
                                       "sensors": s})
    return k_cred.reshape(shape), k_in.reshape(shape)


# ---------------------------------------------------------------- skfuzzy reference


def _skfuzzy_systems(rules: RuleSet) -> dict[str, Any]:
    cached = rules.evaluators.get("systems")
    if cached is not None:
        return cached
    from skfuzzy import control as ctrl

    systems: dict[str, Any] = {}
    for output, stage_in in (("k_cred", STAGE1_INPUTS), ("k_in", STAGE2_INPUTS)):
        ants: dict[str, Any] = {}
        for name in stage_in:
            v = rules.variables[name]
            ant = ctrl.Antecedent(v.universe, name)
            for t in v.terms.values():
                ant[t.name] = t.values
            ants[name] = ant
        v = rules.variables[output]
        cons = ctrl.Consequent(v.universe, output, defuzzify_method="centroid")
        for t in v.terms.values():
            cons[t.name] = t.values

        def build(cond: Cond, ants: dict[str, Any] = ants) -> Any:
            if cond[0] == "is":
                return ants[cond[1]][cond[2]]
            if cond[0] == "not":
                return ~build(cond[1], ants)
            if cond[0] == "and":
                return build(cond[1], ants) & build(cond[2], ants)
            return build(cond[1], ants) | build(cond[2], ants)

        sk_rules = []
        used_inputs: set[str] = set()
        for r in rules.stage_rules(output):
            consequent = cons[r.term] if r.weight == 1.0 else cons[r.term] % float(r.weight)
            sk_rules.append(ctrl.Rule(build(r.cond), consequent, label=f"line {r.line}"))
            used_inputs.update(v for v, _ in cond_vars(r.cond))
        # skfuzzy's array mode fails on a term no rule fires into: give each such term a rule
        # of weight 0, which contributes a zero cut and so changes no result
        for t in v.terms.values():
            if not any(r.term == t.name for r in rules.stage_rules(output)):
                anchor = rules.stage_rules(output)[0].cond
                sk_rules.append(ctrl.Rule(build(anchor), cons[t.name] % 0.0,
                                          label=f"unused term {t.name}"))
        systems[output] = (ctrl.ControlSystem(sk_rules), sorted(used_inputs))
    rules.evaluators["systems"] = systems
    return systems


def direct_gains(rules: RuleSet, quality: Any, motion: Any, neigh: Any, count: Any,
                 age_ms: Any, n_sensors: Any) -> tuple[Any, Any]:
    """Return (k_cred, k_in) computed by scikit-fuzzy's ControlSystemSimulation (reference).

    Arguments as for :func:`k_gains`, with the sensor quality in [0, 1] instead of a kind.
    Scalars give floats. Arrays (broadcast to one shape) give float64 arrays of that shape,
    computed in skfuzzy's array mode (one rule pass for all points). Slow (about 20 ms per
    rule pass): for tests and checks, never for the grid's hot path.
    """
    from skfuzzy import control as ctrl
    from skfuzzy.control.exceptions import EmptyMembershipError, NoTermMembershipsError
    from skfuzzy.defuzzify import EmptyMembershipError as DefuzzEmptyMembershipError

    _SKFUZZY_EMPTY = (EmptyMembershipError, NoTermMembershipsError, DefuzzEmptyMembershipError)
    systems = _skfuzzy_systems(rules)
    vals = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in
                                 (quality, motion, neigh, count, age_ms, n_sensors)))
    scalar = vals[0].ndim == 0
    names = ("quality", "motion", "neighbourhood", "count", "age", "sensors")
    crisp = {n: v.ravel() for n, v in zip(names, vals, strict=True)}
    n_pts = len(crisp["quality"])
    array_mode = not scalar
    out: dict[str, npt.NDArray[np.float64]] = {}
    for output in OUTPUTS:
        system, used = systems[output]
        res = np.empty(n_pts)
        points = [slice(None)] if array_mode else [slice(i, i + 1) for i in range(n_pts)]
        for pts in points:
            sim = ctrl.ControlSystemSimulation(system, cache=False)
            for name in used:
                v = out["k_cred"][pts] if name == "k_cred" else crisp[name][pts]
                sim.input[name] = v if array_mode else float(v[0])
            try:
                with warnings.catch_warnings():
                    # skfuzzy 0.5 calls np.maximum with a positional out argument
                    warnings.simplefilter("ignore", DeprecationWarning)
                    sim.compute()
            except _SKFUZZY_EMPTY:
                sim.output.pop(output, None)
            if output not in sim.output:
                k = pts.start or 0
                where = ", ".join(f"{n}={crisp[n][k]:g}" for n in names if n in used)
                raise rule_error(rules.source, rules.variables[output].line,
                                 f"no rule gives '{output}' a non-zero membership at {where}")
            res[pts] = sim.output[output]
        out[output] = res
    if scalar:
        return float(out["k_cred"][0]), float(out["k_in"][0])
    return out["k_cred"].reshape(vals[0].shape), out["k_in"].reshape(vals[0].shape)


