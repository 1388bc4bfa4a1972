"""The inputs of `aigtool metrics`: the build's map, its decisions, and the simulator's truth.

:class:`BuildMap` gives the build's combined 2D map (global map and base-map window, the raster
``aigtool build`` draws) on any box of cells as a :class:`MapGrid`; :func:`read_decisions` turns
a ``decisions.csv`` into arrays; :func:`read_truth` and :func:`read_truth_feet` read a simulator
``truth.csv`` (the body path, the start pose, the foot touch-downs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.config import LEG_NAMES, Config
from aigtool.errors import DecisionsError, MapFileError, MetricsError
from aigtool.report.builddir import BuildDir
from aigtool.report.decisions import COLUMNS, read_decisions_csv

__all__ = ["DECISION_COLUMNS", "BuildMap", "Decisions", "FootFrame", "MapGrid", "StartPose",
           "TruthFeet", "foot_frame", "load_build_map", "path_from_decisions", "read_decisions",
           "read_truth", "read_truth_feet", "read_truth_path"]

F64 = npt.NDArray[np.float64]

DECISION_COLUMNS = COLUMNS
"""The columns of a ``decisions.csv`` (:data:`aigtool.report.decisions.COLUMNS`)."""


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


def load_build_map(build: BuildDir | Path, cfg: Config) -> BuildMap:
    """Return the maps of `build` (its ``map.aig``).

    Raises
    ------
    BuildDirError
        `build` is not a directory.
    MapFileError
        ``map.aig`` is missing or corrupt.
    """
    return BuildMap(BuildDir.find(build).map_path, cfg)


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
