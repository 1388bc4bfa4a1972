"""Eq. 4-6 and Alg. 2: the credibility of a foot map and the foothold chosen in it.

docs/footholds.md fixes the reading:

- cred(L), eq. 4: ``min(mean, median)`` of the credibilities of the defined cells of L (a
  cell never measured is left out; fewer than a quarter of the cells defined gives 0).
  ``cred(L) <= cred_min`` carries a scan request for the region of L.
- The choice, eq. 5-6: the distance of eq. 5 is normalised by the largest distance in L, so
  the weight of a cell is ``1 / (1 + d / d_max)`` (``k_l = "paper"``): a border cell needs twice
  the credibility of a centre cell. The score of a cell is ``cred * weight``. Undefined cells
  are never chosen; when no cell is defined the decision is "none" and the nominal position is
  kept. Ties go to the cell nearest P_v, then to the lower flat index (``i * n + j``).
- ``k_l = "edge"`` (the default; beyond the paper, docs/footholds.md): the score of a cell at a
  step edge (a defined neighbour more than 3 cm higher or lower, or neighbours spanning more
  than 3 cm) is multiplied by 0.25; the foothold is chosen among the cells within the leg's
  workspace (a disc of ``footholds.workspace_m`` around the leg's nominal touch-down point)
  when one is defined there; and the aim moves within the chosen cell away from an edge.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from aigtool.footholds.footmap import FootMap

__all__ = ["AIM_SHIFT", "EDGE_FACTOR", "EDGE_JUMP_M", "EDGE_RULE", "K_L_CHOICES",
           "MIN_DEFINED_SHARE", "Choice", "Decision", "aim_offset", "choose", "decide",
           "distance_weights", "edge_factors", "map_credibility"]

F64 = npt.NDArray[np.float64]
K_L_CHOICES = ("paper", "edge")
"""Weightings of eq. 5: "paper" = eq. 6; "edge" = eq. 6 and the edge margin
(:func:`edge_factors`)."""
EDGE_JUMP_M = 0.03
"""A cell of L whose height differs from a defined neighbour's by more than this is at an edge."""
EDGE_FACTOR = 0.25
"""With ``k_l = "edge"`` the score of a cell at an edge is multiplied by this."""
EDGE_RULE = "range"
""""range": a cell whose defined neighbours and itself span more than :data:`EDGE_JUMP_M` is at
an edge too (a blurred edge); "jump": only a neighbour that differs by more than it."""


AIM_SHIFT = 0.3
"""With ``k_l = "edge"`` the aim moves this share of a cell away from each side of the chosen
cell that has a neighbour at an edge (:func:`aim_offset`)."""
MIN_DEFINED_SHARE = 0.25
"""cred(L) is 0 (a scan request) when fewer than this share of the cells of L is defined."""


def map_credibility(credibility: npt.ArrayLike, defined: npt.ArrayLike | None = None) -> float:
    """Return cred(L) of eq. 4: min(mean, median) of the credibilities of the defined cells.

    Cells never measured (or out of the foot's reach) carry no credibility either way: they
    are left out of the mean and the median (docs/footholds.md). A foot map with fewer than
    :data:`MIN_DEFINED_SHARE` of its cells defined has cred(L) = 0: there is too little to
    decide on.

    Parameters
    ----------
    credibility : array_like of float, any shape, at least one element
        Cell credibilities in [0, 1]; NaN marks an undefined cell.
    defined : array_like of bool, same shape, optional
        Which cells are defined (default: the cells whose credibility is not NaN).
    """
    c = np.asarray(credibility, dtype=np.float64).ravel()
    if c.size == 0:
        raise ValueError("credibility must hold at least one cell")
    ok = ~np.isnan(c)
    if defined is not None:
        ok &= np.asarray(defined, dtype=np.bool_).ravel()
    c_def = c[ok]
    if c_def.size == 0 or c_def.size < MIN_DEFINED_SHARE * c.size:
        return 0.0
    # The median as np.median computes it (the middle value, or the mean of the two middle
    # ones), without its general machinery: this runs before every step.
    s = np.sort(c_def)
    mid = s.size // 2
    median = s[mid] if s.size % 2 else (s[mid - 1] + s[mid]) / 2.0
    return float(min(c_def.mean(), median))


def edge_factors(elevation_m: npt.ArrayLike) -> F64:
    """Return the edge margin of every cell: :data:`EDGE_FACTOR` at an edge, else 1.

    A defined cell is at an edge when one of its eight neighbours in L is defined and lies
    more than :data:`EDGE_JUMP_M` higher or lower, or (:data:`EDGE_RULE` "range") when its
    defined neighbours and itself span more than that: a foot set down there may land on the
    other level (its position is known to a few centimetres). Beyond the paper
    (docs/footholds.md).
    """
    e = np.asarray(elevation_m, dtype=np.float64)
    n, m = e.shape
    # The eight neighbours and the cell itself as one strided view of the NaN-padded map
    # (the centre's own difference is 0 or NaN, never a jump): a few numpy calls instead of
    # forty, since this runs before every step.
    pad = np.full((n + 2, m + 2), np.nan)
    pad[1:-1, 1:-1] = e
    s0, s1 = pad.strides
    around = np.ndarray((3, 3, n, m), np.float64, pad, 0, (s0, s1, s0, s1))
    with np.errstate(invalid="ignore"):
        jump = (np.abs(around - e) > EDGE_JUMP_M).any(axis=(0, 1))
    if EDGE_RULE == "range":
        # fmax/fmin skip NaN (undefined neighbours); a defined cell's own value is finite.
        flat = around.reshape(9, n, m)
        hi = np.fmax.reduce(flat, axis=0)
        lo = np.fmin.reduce(flat, axis=0)
        with np.errstate(invalid="ignore"):
            jump |= np.isfinite(e) & (hi - lo > EDGE_JUMP_M)
    return np.where(jump, EDGE_FACTOR, 1.0)


def aim_offset(elevation_m: npt.ArrayLike, cell: tuple[int, int], cell_m: float) -> F64:
    """Return the (dx, dy) from the centre of `cell` to the point aimed at (metres).

    Per axis, :data:`AIM_SHIFT` of a cell away from the side whose neighbours (of the eight)
    lie more than :data:`EDGE_JUMP_M` higher or lower, none when both sides have them or
    neither: the point of the cell farther from a step edge. Beyond the paper
    (docs/footholds.md).
    """
    e = np.asarray(elevation_m, dtype=np.float64)
    i, j = cell
    n, m = e.shape
    push = np.zeros(2)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            a, b = i + di, j + dj
            if (di or dj) and 0 <= a < n and 0 <= b < m and abs(e[a, b] - e[i, j]) > EDGE_JUMP_M:
                push -= (di, dj)
    return np.sign(push) * AIM_SHIFT * float(cell_m)


def distance_weights(distance_m: npt.ArrayLike, k_l: str = "paper") -> F64:
    """Return the eq. 5 factor of every cell, shaped like `distance_m`.

    ``k_l = "paper"`` (and ``"edge"``): eq. 6 with the distance normalised by the largest one,
    ``1 / (1 + d / d_max)`` -- 1 at P_v, 1/2 at the farthest cell. All distances 0 give 1.
    """
    if k_l not in K_L_CHOICES:
        raise ValueError(f"k_l must be one of {', '.join(K_L_CHOICES)}, got {k_l!r}")
    d = np.asarray(distance_m, dtype=np.float64)
    d_max = float(d.max()) if d.size else 0.0
    if d_max <= 0.0:
        return np.ones_like(d)
    return 1.0 / (1.0 + d / d_max)


@dataclass(frozen=True)
class Choice:
    """The result of eq. 5 over one foot map.

    Attributes
    ----------
    cell : (int, int) or None
        Index ``[i, j]`` of the chosen cell; None when no cell is defined.
    score : ndarray, shape (n, n), float64
        ``cred * weight`` of every cell; -inf where undefined.
    """

    cell: tuple[int, int] | None
    score: F64


def choose(elevation_m: npt.ArrayLike, credibility: npt.ArrayLike, distance_m: npt.ArrayLike,
           k_l: str = "paper", within: npt.ArrayLike | None = None) -> Choice:
    """Return the cell of eq. 5 (with eq. 6) among the defined cells of a foot map.

    Parameters
    ----------
    elevation_m : array_like, shape (n, m), float
        Cell heights; NaN = undefined (never chosen).
    credibility : array_like, shape (n, m), float
        Cell credibilities in [0, 1].
    distance_m : array_like, shape (n, m), float
        Distance of each cell centre to P_v (metres, xy).
    k_l : {"paper", "edge"}
        The distance weighting (:func:`distance_weights`).
    within : array_like of bool, shape (n, m), optional
        The cells the leg can reach: the choice is made among the defined ones of them, or,
        when none of them is defined, among all defined cells. The edge margin still sees
        every cell of L.
    """
    elev = np.asarray(elevation_m, dtype=np.float64)
    cred = np.asarray(credibility, dtype=np.float64)
    dist = np.asarray(distance_m, dtype=np.float64)
    if elev.ndim != 2 or cred.shape != elev.shape or dist.shape != elev.shape:
        raise ValueError(f"elevation_m, credibility and distance_m must share one 2D shape, got "
                         f"{elev.shape}, {cred.shape}, {dist.shape}")
    defined = np.isfinite(elev)
    weight = distance_weights(dist, k_l)
    if k_l == "edge":
        weight = weight * edge_factors(elev)
    if within is not None:
        reach = defined & np.asarray(within, dtype=np.bool_)
        if reach.any():
            defined = reach
    if not np.isfinite(cred).all():
        cred = np.nan_to_num(cred, nan=0.0)
    score = np.where(defined, cred * weight, -np.inf)
    if not defined.any():
        return Choice(None, score)
    return Choice(divmod(_best_cell(score.ravel(), dist.ravel()), elev.shape[1]), score)


def _best_cell(score: F64, dist: F64) -> int:
    """Return the flat index of the highest score, ties to the nearest, then to the lower index.

    The order of ``np.lexsort((index, dist, -score))[0]``, found by comparisons alone (a
    tenth of the sort's cost on a foot map); where a NaN takes part (lexsort puts them last,
    comparisons find nothing) by the sort itself.
    """
    top = np.flatnonzero(score == score.max())
    if top.size == 1:
        return int(top[0])
    if top.size:
        d = dist[top]
        nearest = np.flatnonzero(d == d.min())
        if nearest.size:
            return int(top[nearest[0]])
    # lexsort: last key first -- highest score, then nearest, then lower index.
    return int(np.lexsort((np.arange(score.size), dist, -score))[0])


@dataclass(frozen=True)
class Decision:
    """One foothold decision of Alg. 2: a leg about to step.

    Attributes
    ----------
    index : int
        Position in the run's decision list (time order).
    t_ns : int
        Lift-off time, int64 ns.
    leg : str
        LF, LM, LR, RF, RM or RR.
    nominal_m : ndarray, shape (3,)
        P_v = P_a + step vector; z = the lifting foot's height (world ``odom``, metres).
    chosen_m : ndarray, shape (3,)
        P_p: centre x, y of the chosen cell and its height; NaN when no cell is defined.
    cred_l : float
        cred(L), eq. 4.
    scan_request : bool
        ``cred_l <= cred_min``.
    n_defined, n_cells : int
        Defined cells of L, and all its cells.
    chosen_cell : (int, int) or None
        Index of the chosen cell in the foot map.
    foot_map : FootMap
        L as it stood at lift-off.
    step_xy_m : ndarray, shape (2,)
        The step vector used (world x, y, metres).
    workspace_xy_m : ndarray, shape (2,)
        Centre of the leg's workspace (world x, y); NaN when unknown.
    """

    index: int
    t_ns: int
    leg: str
    nominal_m: F64
    chosen_m: F64
    cred_l: float
    scan_request: bool
    n_defined: int
    n_cells: int
    chosen_cell: tuple[int, int] | None
    foot_map: FootMap
    step_xy_m: F64
    workspace_xy_m: F64 = dataclasses.field(default_factory=lambda: np.full(2, np.nan))

    @property
    def foothold(self) -> str:
        """Return "chosen" when a cell was chosen, "none" when no cell of L was defined."""
        return "none" if self.chosen_cell is None else "chosen"

    @property
    def lift_m(self) -> F64:
        """Return P_a, the lifting foot's sole at lift-off (world, metres): P_v less the step."""
        return self.nominal_m - np.array([self.step_xy_m[0], self.step_xy_m[1], 0.0])

    @property
    def height_m(self) -> float:
        """Return the chosen height (world z, metres), NaN for "none"."""
        return float(self.chosen_m[2])


def decide(fmap: FootMap, nominal_m: npt.ArrayLike, *, cred_min: float, k_l: str = "paper",
           index: int = 0, t_ns: int = 0, leg: str = "",
           step_xy_m: npt.ArrayLike = (0.0, 0.0),
           workspace_xy_m: npt.ArrayLike | None = None, workspace_m: float = 0.0) -> Decision:
    """Return the decision of Alg. 2 for foot map `fmap` around the nominal position.

    Parameters
    ----------
    fmap : FootMap
        L around P_v (:func:`aigtool.footholds.footmap.foot_map`).
    nominal_m : (float, float, float)
        P_v in the world frame (metres); its x, y should be the centre of `fmap`.
    cred_min : float
        Scan-request threshold of eq. 4 (config ``footholds.cred_min``).
    k_l : {"paper", "edge"}
        Distance weighting of eq. 5.
    index, t_ns, leg, step_xy_m
        Carried into the decision unchanged.
    workspace_xy_m : (float, float), optional
        Centre of the leg's workspace (world x, y), carried into the decision; with
        ``k_l = "edge"`` and ``workspace_m > 0`` the choice is made within ``workspace_m`` of it
        (:func:`choose`, `within`).
    """
    p_v = np.asarray(nominal_m, dtype=np.float64)
    if p_v.shape != (3,):
        raise ValueError(f"nominal_m must be (x, y, z), got shape {p_v.shape}")
    # The cell centres as fmap.centres_xy_m gives them, x by row and y by column: the same
    # floats, without the (n, n, 2) array (this runs before every step).
    o = np.asarray(fmap.origin_xy_m, dtype=np.float64)
    k = (np.arange(fmap.n, dtype=np.float64) + 0.5) * fmap.cell_m
    cx, cy = o[0] + k, o[1] + k
    dist = np.hypot((cx - p_v[0])[:, None], (cy - p_v[1])[None, :])
    defined = fmap.defined
    cred_l = map_credibility(fmap.credibility, defined)
    ws = (np.full(2, np.nan) if workspace_xy_m is None
          else np.asarray(workspace_xy_m, dtype=np.float64).reshape(2).copy())
    within = None
    if k_l == "edge" and workspace_m > 0.0 and np.isfinite(ws).all():
        within = np.hypot((cx - ws[0])[:, None], (cy - ws[1])[None, :]) <= workspace_m
    choice = choose(fmap.elevation_m, fmap.credibility, dist, k_l, within)
    if choice.cell is None:
        chosen = np.full(3, np.nan)
    else:
        i, j = choice.cell
        chosen = np.array([cx[i], cy[j], fmap.elevation_m[i, j]])
        if k_l == "edge":
            chosen[:2] += aim_offset(fmap.elevation_m, (i, j), fmap.cell_m)
    return Decision(index=int(index), t_ns=int(t_ns), leg=str(leg), nominal_m=p_v.copy(),
                    chosen_m=chosen, cred_l=cred_l, scan_request=bool(cred_l <= cred_min),
                    n_defined=int(defined.sum()), n_cells=int(fmap.elevation_m.size),
                    chosen_cell=choice.cell, foot_map=fmap,
                    step_xy_m=np.asarray(step_xy_m, dtype=np.float64).copy(),
                    workspace_xy_m=ws)
