"""Maps and foothold decisions measured against surveyed terrain (`aigtool metrics`).

Everything is compared on the map's own grid: the build's combined 2D map (global map overlaid
with the base map's window, exactly the raster ``aigtool build`` draws) and the survey
rasterised into the same cells (:func:`aigtool.report.survey.rasterise_survey`, the median
height of the survey points in each cell). The definitions are in ``docs/metrics.md``:

- **compared cells**: classified cells of the map (elevation defined, ``cred >= cred_min``)
  whose survey height is defined. Elevation error = map - survey (metres, signed);
  ``elevation_mae_m``, ``elevation_rmse_m`` and ``elevation_p95_m`` (95th percentile of the
  absolute error) are taken over them.
- **coverage**: of the surveyed cells whose centre lies within ``corridor_m`` (0.35 m) of the
  robot's path, the share that is classified in the map.
- **unclassified_fraction**: of the map's defined cells, the share with ``cred < cred_min``
  (the white cells of the paper's Fig. 4; the build summary counts the same cells).
- **false_obstacle_rate**: of the compared cells, the share more than ``obstacle_m`` (3 cm)
  above the survey: ground the map shows as an obstacle that is not there.
- **error vs credibility**: |error| in credibility bins over every defined and surveyed cell
  (unclassified ones included, since that is where low credibility lives), and Spearman's rank
  correlation between credibility and |error| over the same cells.
- **footholds** (from ``decisions.csv``): each chosen foothold is judged by the surveyed
  ground where the foot comes down against the height it expects there, ``dz = survey -
  expected``: ``expected`` when ``|dz| <= tolerance_m``, ``collision`` when the terrain is
  higher (``dz > tolerance_m``: the foot strikes it before it expects to), ``early`` (early
  positive) when it is lower (``dz < -tolerance_m``: the foot expects the ground too early).
  With a truth that lists the feet (``truth.csv`` touch-downs) and decisions that carry P_a
  (``lift_*``), the judgement is in the *foot frame* (:class:`FootFrame`): the foot moves from
  where it truly stands by the step the robot planned, ``chosen - lift``, and expects the
  ground ``chosen_z - lift_z`` above its own height. Otherwise it is in the *map frame*: the
  survey height in the chosen cell against ``chosen_z``; the foot-frame report gives the
  map-frame figures too (``map_frame``). Fractions are of the judged decisions; decisions
  without a foothold ("none") and footholds without survey data are counted separately.
  Upward, downward and level steps are told apart by the survey height there against the
  lifting foot's height, with the edge threshold.
- **edges**: a height jump of more than ``edge_m`` (3 cm) between two side-neighbouring survey
  cells; the edge lies on their shared side. The distance of a foothold to the nearest edge is
  measured from its x, y to the nearest edge midpoint.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import LEG_NAMES, Config
from aigtool.errors import AigtoolError, MapFileError
from aigtool.report.decisions import COLUMNS, DecisionsError, read_decisions_csv
from aigtool.report.survey import Survey, rasterise_survey

__all__ = [
    "DECISION_COLUMNS", "Decisions", "MapGrid", "MetricsError", "MetricsResult",
    "classify_footholds", "compute_metrics", "distance_to_edges", "edge_points",
    "foothold_metrics", "format_table", "load_build_map", "map_metrics", "path_from_decisions",
    "read_decisions", "read_truth", "read_truth_feet", "read_truth_path", "StartPose",
    "FootFrame", "TruthFeet", "foot_frame", "to_json",
    "write_metrics_png",
]

F64 = npt.NDArray[np.float64]

DEFAULT_TOLERANCE_M = 0.02
DEFAULT_CORRIDOR_M = 0.35
DEFAULT_OBSTACLE_M = 0.03
DEFAULT_EDGE_M = 0.03

DECISION_COLUMNS = COLUMNS
OUTCOMES = ("expected", "collision", "early", "none", "unsurveyed")


class MetricsError(AigtoolError):
    """An input of `aigtool metrics` (build, decisions.csv, truth.csv) is missing or malformed."""


# ---------------------------------------------------------------- the map

@dataclass(frozen=True)
class MapGrid:
    """The build's combined 2D map on a box of the grid.

    Attributes
    ----------
    elevation_m : ndarray, shape (bx, by), float64
        Surface height, world z (``odom``) in metres, indexed [x, y]; NaN = undefined.
    credibility : ndarray, shape (bx, by), float64
        Credibility in [0, 1]; 0 where undefined.
    gx0, gy0 : int
        Cell index of element [0, 0]; cell (gx, gy) covers x in [gx * res, (gx + 1) * res).
    resolution_m : float
        Cell side in metres.
    cred_min : float
        The build's classification threshold.
    """

    elevation_m: F64
    credibility: F64
    gx0: int
    gy0: int
    resolution_m: float
    cred_min: float

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Return world x, y in metres of the minimum corner of cell [0, 0]."""
        return self.gx0 * self.resolution_m, self.gy0 * self.resolution_m

    @property
    def box(self) -> tuple[int, int, int, int]:
        """Return the half-open cell box ``(gx0, gy0, gx1, gy1)``."""
        bx, by = self.elevation_m.shape
        return self.gx0, self.gy0, self.gx0 + bx, self.gy0 + by

    @property
    def classified(self) -> npt.NDArray[np.bool_]:
        """Return the mask (bx, by) of classified cells: defined and ``cred >= cred_min``."""
        return np.isfinite(self.elevation_m) & (self.credibility >= self.cred_min)


class BuildMap:
    """The maps of a build's ``map.aig``, able to give the combined raster on any box."""

    def __init__(self, map_path: Path, cfg: Config) -> None:
        from aigtool.grid.basemap import BaseMap
        from aigtool.grid.globalmap import GlobalMap
        from aigtool.report.files import load_map

        layers, meta = load_map(map_path)
        self.global_map = GlobalMap.from_layers(layers, meta, source=str(map_path))
        self.base_map = None
        self.cred_min = float(cfg.grid.cred_min)
        if "base" in meta:
            self.base_map = BaseMap.from_layers(layers, meta, global_map=self.global_map,
                                                source=str(map_path))
            try:
                # The threshold the map was built with, not today's config.
                self.cred_min = float(meta["base"]["grid"]["cred_min"])
            except (KeyError, TypeError, ValueError):
                raise MapFileError(f"{map_path}: meta 'base'.'grid'.'cred_min' missing or not "
                                   f"a number") from None
        self.resolution_m = float(self.global_map.resolution_m)

    def raster(self, box: tuple[int, int, int, int] | None = None) -> MapGrid:
        """Return the combined map on `box` (default: the box ``aigtool build`` draws)."""
        from aigtool.grid.globalmap import combined_raster

        r = combined_raster(self.global_map, self.base_map, box=box)
        return MapGrid(np.asarray(r.elevation_m, dtype=np.float64),
                       np.asarray(r.credibility, dtype=np.float64), int(r.gx0), int(r.gy0),
                       float(r.resolution_m), self.cred_min)


def load_build_map(build_dir: Path, cfg: Config) -> BuildMap:
    """Return the maps of the build in `build_dir` (its ``map.aig``).

    Raises
    ------
    MetricsError
        `build_dir` is not a directory.
    MapFileError
        ``map.aig`` is missing or corrupt.
    """
    if not build_dir.is_dir():
        raise MetricsError(f"{build_dir}: no such build directory (expected the output of "
                           f"`aigtool build`)")
    return BuildMap(build_dir / "map.aig", cfg)


# ---------------------------------------------------------------- decisions and paths

@dataclass(frozen=True)
class Decisions:
    """The rows of a ``decisions.csv``, as arrays (N = rows, in file order).

    Attributes
    ----------
    index, t_ns : ndarray, shape (N,), int64
    leg : ndarray, shape (N,), str
    lift_m, nominal_m, chosen_m : ndarray, shape (N, 3), float64
        World x, y, z in metres of P_a (the lifting foot at lift-off; NaN in a file of an
        older build), P_v and P_p; chosen is NaN where no foothold was chosen.
    cred_l : ndarray, shape (N,), float64
    scan_request : ndarray, shape (N,), bool
    n_defined, n_cells : ndarray, shape (N,), int64
    chosen : ndarray, shape (N,), bool
        ``foothold == "chosen"``.
    path : Path
        The file.
    """

    index: npt.NDArray[np.int64]
    t_ns: npt.NDArray[np.int64]
    leg: npt.NDArray[np.str_]
    lift_m: F64
    nominal_m: F64
    chosen_m: F64
    cred_l: F64
    scan_request: npt.NDArray[np.bool_]
    n_defined: npt.NDArray[np.int64]
    n_cells: npt.NDArray[np.int64]
    chosen: npt.NDArray[np.bool_]
    path: Path = field(default=Path("decisions.csv"))

    def __len__(self) -> int:
        return len(self.index)


def _float(text: str) -> float:
    text = text.strip()
    return math.nan if text == "" or text.lower() == "nan" else float(text)


def read_decisions(path: Path) -> Decisions:
    """Return the decisions in the ``decisions.csv`` at `path`, as arrays.

    Parsing and validation are :func:`aigtool.report.decisions.read_decisions_csv`'s.

    Raises
    ------
    MetricsError
        The file is missing, its header is not :data:`DECISION_COLUMNS`, or a value is
        malformed; the message names the file, line and column.
    """
    try:
        rows = read_decisions_csv(path)
    except DecisionsError as exc:
        raise MetricsError(str(exc)) from None

    def col(name: str, dtype: Any) -> npt.NDArray[Any]:
        return np.asarray([r[name] for r in rows], dtype=dtype)

    def xyz(prefix: str) -> F64:
        if not rows:
            return np.zeros((0, 3))
        return np.stack([col(f"{prefix}_{a}", np.float64) for a in "xyz"], axis=1)

    chosen = np.asarray([r["foothold"] == "chosen" for r in rows], dtype=np.bool_)
    return Decisions(
        index=col("index", np.int64), t_ns=col("t_ns", np.int64), leg=col("leg", np.str_),
        lift_m=xyz("lift"), nominal_m=xyz("nominal"),
        chosen_m=np.where(chosen[:, None], xyz("chosen"), np.nan),
        cred_l=col("cred_L", np.float64), scan_request=col("scan_request", np.bool_),
        n_defined=col("n_defined", np.int64), n_cells=col("n_cells", np.int64),
        chosen=chosen, path=path)


@dataclass(frozen=True)
class StartPose:
    """Where a log's ``odom`` frame lies in a survey's frame (leg odometry starts at the body).

    Attributes
    ----------
    x_m, y_m, yaw_rad : float
        The body's start position and heading in the survey frame.
    ground_z_m : float
        Height of the lowest foot at the start (leg odometry puts it at z = 0).
    """

    x_m: float
    y_m: float
    yaw_rad: float
    ground_z_m: float

    def to_odom(self, points_m: npt.ArrayLike) -> F64:
        """Return points (N, 3) or (N, 2) of the survey frame in the log's ``odom`` frame."""
        p = np.asarray(points_m, dtype=np.float64)
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = p[:, 0] - self.x_m, p[:, 1] - self.y_m
        out = p.copy()
        out[:, 0] = c * dx + s * dy
        out[:, 1] = -s * dx + c * dy
        if p.shape[1] > 2:
            out[:, 2] = p[:, 2] - self.ground_z_m
        return out


def read_truth(path: Path) -> tuple[F64, StartPose]:
    """Return the body path x, y (M, 2) of a simulator ``truth.csv`` and the start pose.

    Both are in the survey's (the simulator's world) frame. The start pose is the first body
    row; its ground height is the lowest touch-down of the first time stamp (the feet standing
    at the start), or the body z minus nothing when there is none.

    Raises
    ------
    MetricsError
        The file is missing, lacks the columns kind, t_ns, x, y, z, yaw, holds no body row, or
        a value is malformed; naming the file and line.
    """
    import pandas as pd

    try:
        frame = pd.read_csv(path, dtype={"kind": str, "leg": str})
    except FileNotFoundError:
        raise MetricsError(f"{path}: no such truth file") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError,
            OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise MetricsError(f"{path}: not a truth.csv table: {first}") from None
    missing = [c for c in ("kind", "t_ns", "x", "y", "z", "yaw") if c not in frame.columns]
    if missing:
        raise MetricsError(f"{path}: expected columns kind, t_ns, x, y, z, yaw, found "
                           f"{', '.join(map(str, frame.columns))}")
    body = frame[frame["kind"] == "body"]
    if body.empty:
        raise MetricsError(f"{path}: no row of kind 'body' (the robot's path)")

    def numbers(rows: Any, name: str) -> F64:
        col = pd.to_numeric(rows[name], errors="coerce")
        if col.isna().any():
            row = int(np.flatnonzero(col.isna().to_numpy())[0])
            raise MetricsError(f"{path}: line {int(rows.index[row]) + 2}, column {name}: "
                               f"expected a number, found {rows[name].iloc[row]!r}")
        return col.to_numpy(dtype=np.float64)

    t = numbers(body, "t_ns")
    order = np.argsort(t, kind="stable")
    xy = np.stack([numbers(body, "x"), numbers(body, "y")], axis=1)[order]
    yaw = numbers(body, "yaw")[order]
    touch = frame[(frame["kind"] == "touchdown")]
    ground = math.nan
    if not touch.empty:
        tt = numbers(touch, "t_ns")
        first = touch[tt == tt.min()]
        if tt.min() <= t[order[0]]:
            ground = float(numbers(first, "z").min())
    if not math.isfinite(ground):
        ground = 0.0
    start = StartPose(float(xy[0, 0]), float(xy[0, 1]), float(yaw[0]), ground)
    return np.ascontiguousarray(xy), start


@dataclass(frozen=True)
class TruthFeet:
    """The true foot touch-downs of a simulator ``truth.csv`` (its ``touchdown`` rows).

    Attributes
    ----------
    t_ns : ndarray, shape (M,), int64
    leg : ndarray, shape (M,), str
    xyz_m : ndarray, shape (M, 3), float64
        The sole where it came down (the first rows: where each foot stands at the start), in
        the truth's frame, or in the log's ``odom`` frame after :meth:`to_odom`.
    """

    t_ns: npt.NDArray[np.int64]
    leg: npt.NDArray[np.str_]
    xyz_m: F64

    def to_odom(self, start: StartPose) -> TruthFeet:
        """Return the touch-downs moved into a leg-odometry log's ``odom`` frame."""
        return TruthFeet(self.t_ns, self.leg, start.to_odom(self.xyz_m))

    def standing(self, leg: npt.ArrayLike, t_ns: npt.ArrayLike) -> F64:
        """Return where each `leg` stood (its latest touch-down at or before `t_ns`), (N, 3).

        NaN where the truth has no touch-down of that leg by then.
        """
        legs = np.asarray(leg, dtype=np.str_)
        times = np.asarray(t_ns, dtype=np.int64)
        out = np.full((len(legs), 3), np.nan)
        for name in np.unique(legs).tolist():
            sel = self.leg == name
            t, xyz = self.t_ns[sel], self.xyz_m[sel]
            order = np.argsort(t, kind="stable")
            t, xyz = t[order], xyz[order]
            rows = np.flatnonzero(legs == name)
            k = np.searchsorted(t, times[rows], side="right") - 1
            ok = k >= 0
            out[rows[ok]] = xyz[k[ok]]
        return out


def read_truth_feet(path: Path) -> TruthFeet | None:
    """Return the touch-down rows of a ``truth.csv`` (None when it has none or no ``leg``).

    Raises
    ------
    MetricsError
        The file cannot be read or a touch-down value is malformed (naming file and line).
    """
    import pandas as pd

    try:
        frame = pd.read_csv(path, dtype={"kind": str, "leg": str})
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError,
            UnicodeDecodeError) as exc:
        raise MetricsError(f"{path}: not a truth.csv table: {exc}") from None
    if not {"kind", "t_ns", "leg", "x", "y", "z"} <= set(frame.columns):
        return None
    touch = frame[frame["kind"] == "touchdown"]
    if touch.empty:
        return None
    cols = []
    for name in ("t_ns", "x", "y", "z"):
        col = pd.to_numeric(touch[name], errors="coerce")
        if col.isna().any():
            row = int(np.flatnonzero(col.isna().to_numpy())[0])
            raise MetricsError(f"{path}: line {int(touch.index[row]) + 2}, column {name}: "
                               f"expected a number, found {touch[name].iloc[row]!r}")
        cols.append(col.to_numpy(dtype=np.float64))
    return TruthFeet(cols[0].astype(np.int64), touch["leg"].to_numpy(dtype=np.str_),
                     np.stack(cols[1:], axis=1))


@dataclass(frozen=True)
class FootFrame:
    """Where the decided footholds lie for the foot that makes the step (robot's own frame).

    The robot moves a foot from where it stands, P_a, by the step it planned in its own
    estimate, ``chosen - lift``; the foot comes down at ``P_a,true + (chosen - lift)`` and
    expects the ground at ``z_a,true + (chosen_z - lift_z)``. The odometry's drift since the
    start does not enter, only its drift between mapping and stepping, which the paper's
    experiment measures (section IV, footnote 3). The heading error of the odometry is
    neglected, and so is the slip of the foot since its touch-down.

    Attributes
    ----------
    target_m : ndarray, shape (N, 3)
        True x, y where the chosen foothold lies, and the height the foot expects there;
        NaN where a decision has no chosen cell, no ``lift_*`` or no truth for its foot.
    nominal_xy_m : ndarray, shape (N, 2)
        True x, y of P_v.
    lift_z_m : ndarray, shape (N,)
        True height of the lifting foot.
    """

    target_m: F64
    nominal_xy_m: F64
    lift_z_m: F64


def foot_frame(dec: Decisions, feet: TruthFeet) -> FootFrame:
    """Return the decisions' footholds in the frame of the foot making the step."""
    true_a = feet.standing(dec.leg, dec.t_ns)
    target = true_a + (dec.chosen_m - dec.lift_m)
    nominal = true_a[:, :2] + (dec.nominal_m[:, :2] - dec.lift_m[:, :2])
    return FootFrame(target, nominal, true_a[:, 2].copy())


def read_truth_path(path: Path) -> F64:
    """Return the body path x, y (M, 2) in metres of a ``truth.csv``, in its own frame."""
    return read_truth(path)[0]


def path_from_decisions(dec: Decisions) -> F64:
    """Return an estimate of the body path x, y (M, 2) from the decisions alone.

    After every decision, once every leg has lifted off at least once: the mean of the latest
    nominal footholds of all legs. The legs' stance positions are symmetric about the body
    (LAURON's are), so this follows the body, a few centimetres ahead of it, for any gait.
    """
    order = np.argsort(dec.t_ns, kind="stable")
    latest: dict[str, F64] = {}
    out: list[F64] = []
    for i in order.tolist():
        latest[str(dec.leg[i])] = dec.nominal_m[i, :2]
        if len(latest) == len(LEG_NAMES):
            out.append(np.mean([latest[k] for k in sorted(latest)], axis=0))
    return np.array(out, dtype=np.float64).reshape(-1, 2)


# ---------------------------------------------------------------- geometry helpers

def _densify(path_xy_m: F64, step_m: float) -> F64:
    """Return the polyline with extra points so that no two neighbours are over `step_m` apart."""
    if len(path_xy_m) < 2:
        return path_xy_m.reshape(-1, 2)
    seg = np.diff(path_xy_m, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / step_m)).astype(np.int64)
    parts = [path_xy_m[:1]]
    for k in np.unique(n).tolist():
        sel = np.flatnonzero(n == k)
        f = (np.arange(1, k + 1) / k)[None, :, None]
        parts.append((path_xy_m[sel][:, None, :] + f * seg[sel][:, None, :]).reshape(-1, 2))
    return np.concatenate(parts)


def _cell_centres(gx0: int, gy0: int, shape: tuple[int, int], res: float) -> F64:
    ix, iy = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    return np.stack([(gx0 + ix + 0.5) * res, (gy0 + iy + 0.5) * res], axis=-1)


def corridor_mask(path_xy_m: npt.ArrayLike, gx0: int, gy0: int, shape: tuple[int, int],
                  resolution_m: float, corridor_m: float) -> npt.NDArray[np.bool_]:
    """Return the mask (bx, by) of cells whose centre is within `corridor_m` of the path.

    The path (M, 2), world x, y in metres, is a polyline; it is sampled every quarter cell,
    so the distance is exact to within an eighth of a cell.
    """
    from scipy.spatial import cKDTree

    path = np.asarray(path_xy_m, dtype=np.float64).reshape(-1, 2)
    path = path[np.isfinite(path).all(axis=1)]
    if len(path) == 0 or shape[0] == 0 or shape[1] == 0:
        return np.zeros(shape, dtype=np.bool_)
    dense = _densify(path, resolution_m / 4.0)
    centres = _cell_centres(gx0, gy0, shape, resolution_m).reshape(-1, 2)
    dist, _ = cKDTree(dense).query(centres, k=1, distance_upper_bound=corridor_m * 1.0001)
    return (dist <= corridor_m).reshape(shape)


def edge_points(survey_z_m: npt.ArrayLike, gx0: int, gy0: int, resolution_m: float,
                edge_m: float = DEFAULT_EDGE_M) -> F64:
    """Return the midpoints (E, 2) of the cell sides across which the survey jumps > `edge_m`.

    Parameters
    ----------
    survey_z_m : array_like, shape (bx, by), float
        Survey raster (NaN = no data; a side with NaN on either side is no edge).
    gx0, gy0 : int
        Cell index of element [0, 0].
    resolution_m : float
        Cell side in metres.
    edge_m : float
        Height jump that makes an edge, metres.

    Returns
    -------
    ndarray, shape (E, 2), float64
        World x, y in metres, x-sides first then y-sides, each in index order.
    """
    z = np.asarray(survey_z_m, dtype=np.float64)
    res = resolution_m
    with np.errstate(invalid="ignore"):
        jx = np.abs(np.diff(z, axis=0)) > edge_m  # between [i, j] and [i + 1, j]
        jy = np.abs(np.diff(z, axis=1)) > edge_m
    ix, iy = np.nonzero(jx)
    px = np.stack([(gx0 + ix + 1.0) * res, (gy0 + iy + 0.5) * res], axis=1)
    ix, iy = np.nonzero(jy)
    py = np.stack([(gx0 + ix + 0.5) * res, (gy0 + iy + 1.0) * res], axis=1)
    return np.concatenate([px, py]).reshape(-1, 2)


def distance_to_edges(points_xy_m: npt.ArrayLike, edges_xy_m: npt.ArrayLike) -> F64:
    """Return the distance (N,) in metres of each point to the nearest edge point; inf if none.

    NaN points give NaN.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    edges = np.asarray(edges_xy_m, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(pts), np.nan)
    ok = np.isfinite(pts).all(axis=1)
    if len(edges) == 0:
        out[ok] = np.inf
        return out
    dist, _ = cKDTree(edges).query(pts[ok], k=1)
    out[ok] = dist
    return out


def sample_raster(raster: npt.ArrayLike, gx0: int, gy0: int, resolution_m: float,
                  points_xy_m: npt.ArrayLike) -> F64:
    """Return the raster value (N,) of the cell holding each point; NaN outside or for NaN."""
    r = np.asarray(raster, dtype=np.float64)
    pts = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(pts), np.nan)
    ok = np.isfinite(pts).all(axis=1)
    g = np.floor(pts[ok] / resolution_m).astype(np.int64)
    ix, iy = g[:, 0] - gx0, g[:, 1] - gy0
    inside = (ix >= 0) & (ix < r.shape[0]) & (iy >= 0) & (iy < r.shape[1])
    vals = np.full(len(g), np.nan)
    vals[inside] = r[ix[inside], iy[inside]]
    out[ok] = vals
    return out


# ---------------------------------------------------------------- map metrics

def _stat(values: F64, fn: Any) -> float | None:
    return float(fn(values)) if values.size else None


def map_metrics(grid: MapGrid, survey_z_m: npt.ArrayLike, *,
                path_xy_m: npt.ArrayLike | None, corridor_m: float = DEFAULT_CORRIDOR_M,
                obstacle_m: float = DEFAULT_OBSTACLE_M) -> dict[str, Any]:
    """Return the map metrics of `grid` against the survey raster (see the module docstring).

    Parameters
    ----------
    grid : MapGrid
        The build's combined map on a box.
    survey_z_m : array_like, shape like ``grid.elevation_m``, float
        The survey rasterised on the same box (NaN = no data).
    path_xy_m : array_like, shape (M, 2), optional
        The robot's path, world x, y in metres; without it coverage is None.
    corridor_m, obstacle_m : float
        Corridor half-width and false-obstacle threshold, metres.

    Returns
    -------
    dict
        JSON-able: ``elevation_mae_m``, ``elevation_rmse_m``, ``elevation_p95_m``,
        ``elevation_bias_m``, ``elevation_max_abs_m``, ``coverage``, ``unclassified_fraction``,
        ``false_obstacle_rate``, ``credibility_bins`` (list), ``spearman_rho``,
        ``spearman_p``, ``cells`` (counts). Values are None where no cell qualifies.
    """
    from scipy.stats import spearmanr

    survey = np.asarray(survey_z_m, dtype=np.float64)
    if survey.shape != grid.elevation_m.shape:
        raise ValueError(f"survey_z_m must have the map's shape {grid.elevation_m.shape}, got "
                         f"{survey.shape}")
    defined = np.isfinite(grid.elevation_m)
    classified = grid.classified
    surveyed = np.isfinite(survey)
    compared = classified & surveyed
    err = grid.elevation_m - survey
    e = err[compared]
    ae = np.abs(e)
    out: dict[str, Any] = {
        "elevation_mae_m": _stat(ae, np.mean),
        "elevation_rmse_m": _stat(e, lambda v: np.sqrt(np.mean(v * v))),
        "elevation_p95_m": _stat(ae, lambda v: np.percentile(v, 95)),
        "elevation_bias_m": _stat(e, np.mean),
        "elevation_max_abs_m": _stat(ae, np.max),
        "unclassified_fraction": float((defined & ~classified).sum() / defined.sum())
        if defined.any() else None,
        "false_obstacle_rate": float((e > obstacle_m).sum() / e.size) if e.size else None,
    }
    corridor_cells = 0
    if path_xy_m is not None:
        corridor = corridor_mask(path_xy_m, grid.gx0, grid.gy0, grid.elevation_m.shape,
                                 grid.resolution_m, corridor_m) & surveyed
        corridor_cells = int(corridor.sum())
        out["coverage"] = float((corridor & classified).sum() / corridor_cells) \
            if corridor_cells else None
    else:
        out["coverage"] = None
    # error against credibility, over every defined and surveyed cell
    both = defined & surveyed
    cred, abs_err = grid.credibility[both], np.abs(err[both])
    edges = np.unique(np.r_[np.linspace(0.0, 1.0, 11), grid.cred_min])
    bins = []
    which = np.clip(np.searchsorted(edges, cred, side="right") - 1, 0, len(edges) - 2)
    for b in range(len(edges) - 1):
        sel = which == b
        if not sel.any():
            continue
        v = abs_err[sel]
        bins.append({"cred_lo": float(edges[b]), "cred_hi": float(edges[b + 1]),
                     "cells": int(sel.sum()), "mae_m": float(v.mean()),
                     "p95_m": float(np.percentile(v, 95)),
                     "classified": bool(edges[b] >= grid.cred_min)})
    out["credibility_bins"] = bins
    if cred.size >= 3 and np.ptp(cred) > 0 and np.ptp(abs_err) > 0:
        res = spearmanr(cred, abs_err)
        out["spearman_rho"] = float(res.statistic)
        out["spearman_p"] = float(res.pvalue)
    else:
        out["spearman_rho"] = out["spearman_p"] = None
    out["cells"] = {"defined": int(defined.sum()), "classified": int(classified.sum()),
                    "surveyed": int(surveyed.sum()), "compared": int(compared.sum()),
                    "false_obstacle": int((e > obstacle_m).sum()),
                    "corridor": corridor_cells}
    return out


# ---------------------------------------------------------------- foothold metrics

def _where_judged(dec: Decisions, frame: FootFrame | None) -> tuple[F64, F64, F64, F64]:
    """Return the chosen x, y and expected z, the nominal x, y and the lifting foot's z.

    In the map frame (`frame` None) these are the decision's own values; in the foot frame
    (:class:`FootFrame`) a decision without a foot-frame position keeps its map-frame ones.
    """
    chosen_xy, chosen_z = dec.chosen_m[:, :2], dec.chosen_m[:, 2]
    nominal_xy, lift_z = dec.nominal_m[:, :2], dec.nominal_m[:, 2]
    if frame is None:
        return chosen_xy, chosen_z, nominal_xy, lift_z
    ok: npt.NDArray[np.bool_] = np.asarray(np.isfinite(frame.target_m).all(axis=1))
    return (np.where(ok[:, None], frame.target_m[:, :2], chosen_xy),
            np.where(ok, frame.target_m[:, 2], chosen_z),
            np.where(ok[:, None], frame.nominal_xy_m, nominal_xy),
            np.where(ok, frame.lift_z_m, lift_z))


def classify_footholds(dec: Decisions, survey_z_m: npt.ArrayLike, gx0: int, gy0: int,
                       resolution_m: float, tolerance_m: float = DEFAULT_TOLERANCE_M, *,
                       frame: FootFrame | None = None) -> tuple[npt.NDArray[np.str_], F64]:
    """Return each decision's outcome and ``dz = survey - expected z`` (metres, NaN if unjudged).

    Map frame (`frame` None): the survey height in the chosen cell against ``chosen_z``. Foot
    frame: the survey height where the foot truly comes down against the height it expects
    there (:class:`FootFrame`). Outcomes (N,): "expected", "collision", "early", "none" (no
    foothold chosen) or "unsurveyed" (no survey height there).
    """
    if not (math.isfinite(tolerance_m) and tolerance_m >= 0):
        raise ValueError(f"tolerance_m must be >= 0, got {tolerance_m!r}")
    xy, expected_z, _, _ = _where_judged(dec, frame)
    surveyed = sample_raster(survey_z_m, gx0, gy0, resolution_m, xy)
    dz = surveyed - expected_z
    out = np.full(len(dec), "unsurveyed", dtype="<U10")
    out[~dec.chosen] = "none"
    judged = dec.chosen & np.isfinite(dz)
    out[judged & (np.abs(dz) <= tolerance_m)] = "expected"
    out[judged & (dz > tolerance_m)] = "collision"
    out[judged & (dz < -tolerance_m)] = "early"
    return out, np.where(judged, dz, np.nan)


def _outcome_summary(outcome: npt.NDArray[np.str_]) -> dict[str, Any]:
    judged = np.isin(outcome, ("expected", "collision", "early"))
    n = int(judged.sum())
    out: dict[str, Any] = {"count": int(len(outcome)), "judged": n}
    for name in ("expected", "collision", "early"):
        k = int((outcome == name).sum())
        out[name] = k / n if n else None
        out[f"{name}_n"] = k
    out["none"] = int((outcome == "none").sum())
    out["unsurveyed"] = int((outcome == "unsurveyed").sum())
    return out


def _median(v: F64) -> float | None:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def foothold_metrics(dec: Decisions, survey_z_m: npt.ArrayLike, gx0: int, gy0: int,
                     resolution_m: float, *, tolerance_m: float = DEFAULT_TOLERANCE_M,
                     edge_m: float = DEFAULT_EDGE_M,
                     frame: FootFrame | None = None) -> dict[str, Any]:
    """Return the foothold metrics, overall, per leg and per step kind (module docstring).

    Returns
    -------
    dict
        JSON-able. Top level: ``count`` (decisions), ``judged``, ``expected``, ``collision``,
        ``early`` (fractions of the judged, None if none), their ``*_n`` counts, ``none``,
        ``unsurveyed``, ``scan_request_share``, ``edge_distance`` (medians in metres of the
        chosen and nominal footholds, and the shares within one cell of an edge),
        ``mean_dz_m``, ``per_leg`` {leg: same keys} and ``steps`` {"up", "down", "level"}.
        All judged in the map frame, or with `frame` in the foot frame (:class:`FootFrame`);
        ``frame`` says which.
    """
    outcome, dz = classify_footholds(dec, survey_z_m, gx0, gy0, resolution_m, tolerance_m,
                                     frame=frame)
    chosen_xy, _, nominal_xy, lift_z = _where_judged(dec, frame)
    edges = edge_points(survey_z_m, gx0, gy0, resolution_m, edge_m)
    d_chosen = distance_to_edges(chosen_xy, edges)
    d_nominal = distance_to_edges(nominal_xy, edges)
    z_at_chosen = sample_raster(survey_z_m, gx0, gy0, resolution_m, chosen_xy)
    rise = z_at_chosen - lift_z
    kind = np.full(len(dec), "", dtype="<U5")
    with np.errstate(invalid="ignore"):
        kind[rise > edge_m] = "up"
        kind[rise < -edge_m] = "down"
        kind[np.abs(rise) <= edge_m] = "level"

    def summary(sel: npt.NDArray[np.bool_]) -> dict[str, Any]:
        s = _outcome_summary(outcome[sel])
        n = int(sel.sum())
        s["scan_request_share"] = float(dec.scan_request[sel].sum() / n) if n else None
        dc, dn = d_chosen[sel], d_nominal[sel]
        s["edge_distance"] = {
            "chosen_median_m": _median(dc), "nominal_median_m": _median(dn),
            "chosen_within_cell": float((dc[np.isfinite(dc)] < resolution_m).mean())
            if np.isfinite(dc).any() else None,
            "nominal_within_cell": float((dn[np.isfinite(dn)] < resolution_m).mean())
            if np.isfinite(dn).any() else None}
        s["mean_dz_m"] = float(np.nanmean(dz[sel])) if np.isfinite(dz[sel]).any() else None
        return s

    every = np.ones(len(dec), dtype=np.bool_)
    out = summary(every)
    out["frame"] = "map" if frame is None else "foot"
    out["tolerance_m"] = float(tolerance_m)
    out["edge_m"] = float(edge_m)
    out["edges"] = int(len(edges))
    out["per_leg"] = {leg: summary(dec.leg == leg) for leg in LEG_NAMES
                      if (dec.leg == leg).any()}
    out["steps"] = {k: summary(kind == k) for k in ("up", "down", "level")}
    return out


# ---------------------------------------------------------------- the whole run

@dataclass
class MetricsResult:
    """What :func:`compute_metrics` measured, and the arrays the PNG is drawn from."""

    report: dict[str, Any]
    grid: MapGrid
    survey_z_m: F64
    path_xy_m: F64 | None
    decisions: Decisions | None
    outcomes: npt.NDArray[np.str_] | None


def _pose_source(build_dir: Path) -> str | None:
    """Return the build's pose source from its ``summary.json``, None when it cannot be read."""
    try:
        summary = json.loads((build_dir / "summary.json").read_text(encoding="utf-8"))
        source = summary["pose_source"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return source if isinstance(source, str) else None


def _union(boxes: Sequence[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
            max(b[3] for b in boxes))


def _points_box(xy: F64, res: float, margin_m: float) -> tuple[int, int, int, int] | None:
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) == 0:
        return None
    lo = np.floor((xy.min(axis=0) - margin_m) / res).astype(np.int64)
    hi = np.floor((xy.max(axis=0) + margin_m) / res).astype(np.int64) + 1
    return int(lo[0]), int(lo[1]), int(hi[0]), int(hi[1])


def compute_metrics(build_dir: Path, survey: Survey, cfg: Config, *,
                    tolerance_m: float = DEFAULT_TOLERANCE_M,
                    corridor_m: float = DEFAULT_CORRIDOR_M,
                    obstacle_m: float = DEFAULT_OBSTACLE_M, edge_m: float = DEFAULT_EDGE_M,
                    truth_path: Path | None = None,
                    decisions_path: Path | None = None, align: bool = True) -> MetricsResult:
    """Return every metric of the build in `build_dir` against `survey`.

    Parameters
    ----------
    build_dir : Path
        Output directory of ``aigtool build`` (``map.aig``; ``decisions.csv`` if present).
    survey : Survey
        The surveyed terrain.
    cfg : Config
        Configuration (gain table of the base map; ``grid.cred_min`` if the map lacks it).
    tolerance_m, corridor_m, obstacle_m, edge_m : float
        See the module docstring.
    truth_path : Path, optional
        A ``truth.csv`` whose body rows give the path for coverage; otherwise the path is
        estimated from the decisions (:func:`path_from_decisions`). When the build's pose came
        from leg odometry (``summary.json`` ``pose_source`` "legs"), its ``odom`` frame starts
        at the body, so with `align` the survey and the path are moved into it by the start
        pose of the truth (:class:`StartPose`).
    decisions_path : Path, optional
        Default ``build_dir / "decisions.csv"``; a missing default file means no foothold
        metrics, a missing given one is an error.

    Raises
    ------
    MetricsError, MapFileError
        Missing or malformed inputs, naming the file.
    """
    for name, v in (("tolerance_m", tolerance_m), ("corridor_m", corridor_m),
                    ("obstacle_m", obstacle_m), ("edge_m", edge_m)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    bmap = load_build_map(build_dir, cfg)
    res = bmap.resolution_m
    notes: list[str] = []
    dec: Decisions | None = None
    given = decisions_path is not None
    dpath = decisions_path if given else build_dir / "decisions.csv"
    assert dpath is not None
    if given or dpath.exists():
        dec = read_decisions(dpath)
    else:
        notes.append(f"{dpath}: no decisions file, so no foothold metrics")
    pose_source = _pose_source(build_dir)
    survey_pts = survey.points_m
    frame = "survey taken as given, in the map's odom frame"
    path_xy: F64 | None
    feet: TruthFeet | None = None
    if truth_path is not None:
        path_xy, start = read_truth(truth_path)
        feet = read_truth_feet(truth_path)
        path_source = str(truth_path)
        if align and pose_source == "legs":
            survey_pts = start.to_odom(survey_pts)
            path_xy = start.to_odom(path_xy)
            feet = None if feet is None else feet.to_odom(start)
            frame = (f"survey and path moved into the log's odom frame (leg odometry starts at "
                     f"the body): start x {start.x_m:.3f} m, y {start.y_m:.3f} m, yaw "
                     f"{start.yaw_rad:.4f} rad, ground z {start.ground_z_m:.3f} m from the truth")
    elif dec is not None and len(path_from_decisions(dec)):
        path_xy = path_from_decisions(dec)
        path_source = "estimated from the decisions (mean of the latest nominal footholds)"
    else:
        path_xy = None
        path_source = None
        notes.append("no robot path (give --truth, or build with decisions): no coverage")
    default = bmap.raster()
    boxes = [default.box]
    if path_xy is not None:
        pb = _points_box(path_xy, res, corridor_m + res)
        if pb is not None:
            boxes.append(pb)
    if dec is not None:
        for pts in (dec.nominal_m[:, :2], dec.chosen_m[:, :2]):
            pb = _points_box(pts, res, 2 * res)
            if pb is not None:
                boxes.append(pb)
    box = _union(boxes)
    grid = bmap.raster(box) if box != default.box else default
    survey_z = rasterise_survey(survey_pts, res, grid.gx0, grid.gy0,
                                *grid.elevation_m.shape)
    report: dict[str, Any] = map_metrics(grid, survey_z, path_xy_m=path_xy,
                                         corridor_m=corridor_m, obstacle_m=obstacle_m)
    if report["cells"]["compared"] == 0:
        smin, smax = survey_pts.min(axis=0), survey_pts.max(axis=0)
        x0, y0 = grid.origin_xy_m
        x1 = x0 + grid.elevation_m.shape[0] * res
        y1 = y0 + grid.elevation_m.shape[1] * res
        notes.append(f"the survey (x {smin[0]:.2f}..{smax[0]:.2f} m, y {smin[1]:.2f}.."
                     f"{smax[1]:.2f} m) does not overlap the map's classified cells (x "
                     f"{x0:.2f}..{x1:.2f} m, y {y0:.2f}..{y1:.2f} m): is it in the map's frame?")
    outcomes = None
    if dec is not None:
        ff = None
        if feet is not None and np.isfinite(dec.lift_m).all(axis=1).any():
            ff = foot_frame(dec, feet)
        elif truth_path is not None:
            notes.append("footholds judged in the map frame: the decisions carry no lift_* "
                         "(an older build) or the truth no touch-downs")
        report["footholds"] = foothold_metrics(dec, survey_z, grid.gx0, grid.gy0, res,
                                               tolerance_m=tolerance_m, edge_m=edge_m,
                                               frame=ff)
        outcomes, _ = classify_footholds(dec, survey_z, grid.gx0, grid.gy0, res, tolerance_m,
                                         frame=ff)
        if ff is not None:
            # the same decisions judged at their map coordinates, for comparison
            mf = foothold_metrics(dec, survey_z, grid.gx0, grid.gy0, res,
                                  tolerance_m=tolerance_m, edge_m=edge_m)
            report["footholds"]["map_frame"] = {
                **{k: mf[k] for k in ("judged", "expected", "collision", "early",
                                      "expected_n", "collision_n", "early_n", "mean_dz_m")},
                "up": {k: mf["steps"]["up"][k] for k in ("count", "expected", "collision",
                                                          "early")}}
    else:
        report["footholds"] = {"count": 0, "judged": 0, "expected": None, "collision": None,
                               "early": None, "none": 0, "unsurveyed": 0,
                               "tolerance_m": float(tolerance_m)}
    report["survey"] = {"path": str(survey.path), "kind": survey.kind, "units": survey.units,
                        "points": int(len(survey.points_m)), "points_read": survey.n_read}
    report["build"] = {"path": str(build_dir), "cred_min": grid.cred_min, "resolution_m": res,
                       "box_cells": [grid.gx0, grid.gy0, *grid.elevation_m.shape],
                       "decisions": str(dpath) if dec is not None else None}
    report["parameters"] = {"tolerance_m": tolerance_m, "corridor_m": corridor_m,
                            "obstacle_m": obstacle_m, "edge_m": edge_m,
                            "path": path_source, "frame": frame,
                            "pose_source": pose_source}
    report["notes"] = notes
    return MetricsResult(report, grid, survey_z, path_xy, dec, outcomes)


# ---------------------------------------------------------------- output

def _clean(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return round(f, 6) if math.isfinite(f) else None
    return value


def to_json(report: Mapping[str, Any]) -> str:
    """Return the report as one JSON object (sorted keys, floats to 6 decimals, NaN/inf null)."""
    return json.dumps(_clean(report), indent=2, sort_keys=True, allow_nan=False)


def _cm(v: float | None, signed: bool = False) -> str:
    if v is None:
        return "-"
    return f"{v * 100:+.2f}" if signed else f"{v * 100:.2f}"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{v * 100:.1f} %"


def format_table(report: Mapping[str, Any]) -> str:
    """Return the human-readable table of a :func:`compute_metrics` report."""
    s, b, p, c = report["survey"], report["build"], report["parameters"], report["cells"]
    lines = [f"survey        {s['path']} ({s['kind']}, {s['points']} points; {s['units']})",
             f"build         {b['path']} (cells {b['resolution_m']} m, cred_min {b['cred_min']})",
             f"cells         {c['defined']} defined, {c['classified']} classified, "
             f"{c['surveyed']} surveyed, {c['compared']} compared",
             f"elevation     MAE {_cm(report['elevation_mae_m'])} cm, RMSE "
             f"{_cm(report['elevation_rmse_m'])} cm, p95 {_cm(report['elevation_p95_m'])} cm, "
             f"bias {_cm(report['elevation_bias_m'], True)} cm, max "
             f"{_cm(report['elevation_max_abs_m'])} cm (classified cells)",
             f"coverage      {_pct(report['coverage'])} of {c['corridor']} surveyed cells within "
             f"{p['corridor_m']} m of the path ({p['path'] or 'none'})",
             f"unclassified  {_pct(report['unclassified_fraction'])} of the defined cells",
             f"false obst.   {_pct(report['false_obstacle_rate'])} of the compared cells "
             f"({c['false_obstacle']} > {p['obstacle_m'] * 100:g} cm above the survey)"]
    rho = report["spearman_rho"]
    lines.append("error vs credibility (defined and surveyed cells): Spearman rho "
                 + ("-" if rho is None else f"{rho:+.3f}"))
    lines.append("  credibility     cells   MAE cm   p95 cm")
    for row in report["credibility_bins"]:
        mark = "" if row["classified"] else "  (unclassified)"
        lines.append(f"  {row['cred_lo']:.2f}-{row['cred_hi']:.2f}  {row['cells']:>10} "
                     f"{row['mae_m'] * 100:>8.2f} {row['p95_m'] * 100:>8.2f}{mark}")
    f = report["footholds"]
    if f["count"]:
        lines.append(f"footholds     {f['count']} decisions: {f['judged']} judged, {f['none']} "
                     f"without foothold, {f['unsurveyed']} chosen cells unsurveyed; tolerance "
                     f"{f['tolerance_m'] * 100:g} cm, edges > {f['edge_m'] * 100:g} cm; judged "
                     + ("where the foot comes down (foot frame)" if f.get("frame") == "foot"
                        else "at the chosen cell (map frame)"))
        m = f.get("map_frame")
        if m:
            lines.append(f"  at the chosen cells instead (map frame): expected "
                         f"{_pct(m['expected'])}, collision {_pct(m['collision'])}, early "
                         f"{_pct(m['early'])}; up steps {m['up']['count']}: expected "
                         f"{_pct(m['up']['expected'])}, collision {_pct(m['up']['collision'])}")
        lines.append("  group         n  expected collision    early   scan  mean dz cm  "
                     "edge dist cm chosen/nominal")
        groups = [(leg, g) for leg, g in f["per_leg"].items()] + [("all", f)] + \
            [(f"{k} steps", g) for k, g in f["steps"].items()]
        for name, g in groups:
            ed = g["edge_distance"]
            lines.append(f"  {name:<12}{g['count']:>4} {_pct(g['expected']):>9} "
                         f"{_pct(g['collision']):>9} {_pct(g['early']):>8} "
                         f"{_pct(g['scan_request_share']):>6} {_cm(g['mean_dz_m'], True):>10}  "
                         f"{_cm(ed['chosen_median_m'])}/{_cm(ed['nominal_median_m'])}")
    for note in report["notes"]:
        lines.append(f"note          {note}")
    return "\n".join(lines)


OUTCOME_STYLE = {"expected": ("o", "#2ca02c"), "collision": ("x", "#d62728"),
                 "early": ("^", "#ff7f0e"), "none": ("s", "#7f7f7f"),
                 "unsurveyed": ("+", "#9467bd")}
ERROR_CMAP = "RdBu_r"
ERROR_RANGE_M = 0.05


def write_metrics_png(path: Path, result: MetricsResult, *, force: bool = False) -> Path:
    """Return `path` after writing the error map with the foothold outcomes drawn on it.

    Classified cells with survey data are coloured by map - survey (red = map too high, blue =
    too low, saturating at +-5 cm); other cells are white. Each judged foothold is a marker
    at its chosen x, y by outcome; the robot path is a line. Deterministic bytes, as
    :mod:`aigtool.report.png` writes them.

    Raises
    ------
    OutputError
        `path` exists without `force`, or cannot be written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import Normalize
    from matplotlib.figure import Figure

    from aigtool.report.files import write_bytes_atomic
    from aigtool.report.png import DPI, FIGSIZE_IN, PATH_COLOR, _default_style, _png_bytes

    g = result.grid
    err = g.elevation_m - result.survey_z_m
    mask = ~(g.classified & np.isfinite(result.survey_z_m))
    nx, ny = err.shape
    x0, y0 = g.origin_xy_m
    x1, y1 = x0 + nx * g.resolution_m, y0 + ny * g.resolution_m
    import matplotlib as mpl

    cmap = mpl.colormaps[ERROR_CMAP].with_extremes(bad="white")
    with _default_style():
        fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        image = np.ma.masked_array(np.nan_to_num(err).T, mask=mask.T)
        mappable = ax.imshow(image, cmap=cmap, norm=Normalize(-ERROR_RANGE_M, ERROR_RANGE_M),
                             origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest",
                             aspect="equal")
        if result.path_xy_m is not None and len(result.path_xy_m):
            ax.plot(result.path_xy_m[:, 0], result.path_xy_m[:, 1], color=PATH_COLOR,
                    linewidth=0.8, label="robot path")
        if result.decisions is not None and result.outcomes is not None:
            dec = result.decisions
            for name in OUTCOMES:
                sel = result.outcomes == name
                if not sel.any():
                    continue
                xy = np.where(dec.chosen[sel][:, None], dec.chosen_m[sel, :2],
                              dec.nominal_m[sel, :2])
                marker, color = OUTCOME_STYLE[name]
                ax.scatter(xy[:, 0], xy[:, 1], s=9, marker=marker, c=color, linewidths=0.8,
                           label=f"{name} ({int(sel.sum())})")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize="x-small")
        ax.set_xlim(x0, x1 if nx else x0 + g.resolution_m)
        ax.set_ylim(y0, y1 if ny else y0 + g.resolution_m)
        ax.set_xlabel("x [m] (odom)")
        ax.set_ylabel("y [m] (odom)")
        mae = result.report.get("elevation_mae_m")
        ax.set_title("map - survey" + ("" if mae is None else f", MAE {mae * 100:.2f} cm"))
        cax = ax.inset_axes((1.03, 0.0, 0.04, 1.0))
        fig.colorbar(mappable, cax=cax).set_label("elevation error [m]")
    return write_bytes_atomic(path, _png_bytes(fig), force)
