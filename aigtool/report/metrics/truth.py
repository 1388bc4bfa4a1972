"""Ground truth for `aigtool metrics`: trajectories in plain formats, and rigid alignment.

:func:`read_trajectory` reads a body trajectory from

- the simulator's ``truth.csv`` (header ``kind,t_ns,leg,x,y,z,roll,pitch,yaw``; its ``body``
  rows);
- a plain CSV with a header naming its columns: a time ``t_ns`` (integer nanoseconds) or ``t``
  (seconds), the position ``x, y, z`` (metres), and optionally the heading as ``yaw``
  (radians) or a quaternion ``qx, qy, qz, qw``; other columns are ignored;
- the TUM format that trajectory tools (evo, the TUM RGB-D benchmark) write: one pose a line,
  ``t x y z qx qy qz qw`` separated by blanks, ``t`` in seconds, ``#`` lines comments.

:class:`Rigid` is a rigid transform; :func:`umeyama` the least-squares rigid fit of two point
sets (Umeyama 1991, without scale); :func:`fit_yaw` the fit about the vertical that
``--align fit`` uses; :func:`parse_transform` reads a ``--survey-transform``. Definitions and
choices: docs/metrics.md, "Ground truth".
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
import numpy.typing as npt

from aigtool.errors import MetricsError

__all__ = ["ALIGN_MODES", "Rigid", "Trajectory", "align_first", "align_fit", "fit_yaw",
           "parse_transform", "read_build_path", "read_trajectory", "umeyama"]

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

ALIGN_MODES = ("auto", "first", "fit", "none")
"""The values of ``metrics --align`` (docs/metrics.md)."""

MIN_FIT_SPREAD_M = 0.10
"""``--align fit`` needs the path to spread this far (RMS about its centre, metres): a sensor
that never moved leaves the heading undetermined."""


@dataclass(frozen=True)
class Rigid:
    """A rigid transform ``p -> R p + t`` (metres).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
    translation_m : ndarray, shape (3,)
    """

    rotation: F64
    translation_m: F64

    @classmethod
    def identity(cls) -> Rigid:
        """Return the identity."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_yaw(cls, yaw_rad: float, translation_m: npt.ArrayLike) -> Rigid:
        """Return the rotation by `yaw_rad` about z, then the translation."""
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(rot, np.asarray(translation_m, dtype=np.float64).reshape(3))

    @property
    def yaw_rad(self) -> float:
        """Return the heading of the rotation about z (radians)."""
        return math.atan2(float(self.rotation[1, 0]), float(self.rotation[0, 0]))

    def then(self, other: Rigid) -> Rigid:
        """Return the transform that applies self, then `other`."""
        return Rigid(other.rotation @ self.rotation,
                     other.rotation @ self.translation_m + other.translation_m)

    def apply(self, points_m: npt.ArrayLike) -> F64:
        """Return points (N, 3) transformed; points (N, 2) are taken at z = 0 and stay 2D."""
        p = np.asarray(points_m, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise ValueError(f"points must have shape (N, 2) or (N, 3), got {p.shape}")
        if p.shape[1] == 2:
            full = np.column_stack([p, np.zeros(len(p))])
            return np.ascontiguousarray((full @ self.rotation.T + self.translation_m)[:, :2])
        return np.ascontiguousarray(p @ self.rotation.T + self.translation_m)

    def describe(self) -> str:
        """Return the transform in one line: translation and heading (and tilt, if any)."""
        t = self.translation_m
        text = (f"translation x {t[0]:.3f} m, y {t[1]:.3f} m, z {t[2]:.3f} m, yaw "
                f"{math.degrees(self.yaw_rad):.2f} deg")
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(self.rotation[2, 2])))))
        return text + (f", tilt {tilt:.2f} deg" if tilt > 1e-6 else "")


@dataclass(frozen=True)
class Trajectory:
    """A body trajectory read from a truth file, in the file's own frame.

    Attributes
    ----------
    t_ns : ndarray, shape (M,), int64
        Time of each pose, ns, ascending.
    xyz_m : ndarray, shape (M, 3)
    yaw_rad : ndarray, shape (M,) or None
        Heading about z, when the file gives one (``yaw`` or a quaternion).
    path : Path
    kind : str
        ``simulator``, ``csv`` or ``tum``.
    """

    t_ns: I64
    xyz_m: F64
    yaw_rad: F64 | None
    path: Path
    kind: str

    def __len__(self) -> int:
        return len(self.t_ns)


def _yaw_of_quaternions(q: F64) -> F64:
    qx, qy, qz, qw = q.T
    return np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _seconds_to_ns(text: str) -> int:
    """Return the seconds written in `text` as integer ns, exactly (no float rounding)."""
    return int((Decimal(text.strip()) * 1_000_000_000).to_integral_value())


def _numbers(path: Path, rows: list[list[str]], lines: list[int], col: int,
             name: str) -> F64:
    out = np.empty(len(rows))
    for k, row in enumerate(rows):
        text = row[col].strip() if col < len(row) else ""
        try:
            out[k] = float(text)
        except ValueError:
            out[k] = math.nan
        if not math.isfinite(out[k]):
            raise MetricsError(f"{path}: line {lines[k]}, column {name}: expected a number, "
                               f"found {text!r}")
    return out


def _times(path: Path, rows: list[list[str]], lines: list[int], col: int, name: str) -> I64:
    out = np.empty(len(rows), dtype=np.int64)
    for k, row in enumerate(rows):
        text = row[col].strip() if col < len(row) else ""
        try:
            out[k] = int(text) if name == "t_ns" else _seconds_to_ns(text)
        except (ValueError, InvalidOperation, OverflowError):
            raise MetricsError(f"{path}: line {lines[k]}, column {name}: expected "
                               f"{'an integer' if name == 't_ns' else 'a number'}, found "
                               f"{text!r}") from None
    return out


def _first_line(path: Path) -> str:
    try:
        with path.open(encoding="utf-8") as fh:
            for line in fh:
                if line.strip() and not line.lstrip().startswith("#"):
                    return line
    except FileNotFoundError:
        raise MetricsError(f"{path}: no such truth file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MetricsError(f"{path}: cannot read the truth file: {exc}") from None
    raise MetricsError(f"{path}: empty truth file (no pose)")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def read_trajectory(path: str | Path) -> Trajectory:
    """Return the body trajectory of a truth file: simulator ``truth.csv``, plain CSV or TUM.

    A file whose first line (comments aside) is all numbers separated by blanks is TUM; one
    with a header is CSV (the simulator's when it has a ``kind`` column: its ``body`` rows).
    Poses are sorted by time (stably).

    Raises
    ------
    MetricsError
        One line naming the file and the place: the file is missing or empty; a column the
        trajectory needs is missing (naming it); a value is not a number (naming line and
        column); a TUM line has not 8 values; no pose.
    """
    path = Path(path)
    first = _first_line(path)
    words = first.split()
    if "," not in first and words and all(_is_number(w) for w in words):
        traj = _read_tum(path)
    else:
        traj = _read_csv(path)
    if not len(traj):
        raise MetricsError(f"{path}: no pose in the truth file")
    order = np.argsort(traj.t_ns, kind="stable")
    return Trajectory(traj.t_ns[order], traj.xyz_m[order],
                      None if traj.yaw_rad is None else traj.yaw_rad[order], path, traj.kind)


def _read_tum(path: Path) -> Trajectory:
    rows: list[list[str]] = []
    lines: list[int] = []
    with path.open(encoding="utf-8") as fh:
        for no, line in enumerate(fh, start=1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            words = line.split()
            if len(words) != 8:
                raise MetricsError(f"{path}: line {no}: expected 8 values (TUM format: t x y z "
                                   f"qx qy qz qw), found {len(words)}")
            rows.append(words)
            lines.append(no)
    names = ("t", "x", "y", "z", "qx", "qy", "qz", "qw")
    t = _times(path, rows, lines, 0, "t")
    vals = [_numbers(path, rows, lines, k, names[k]) for k in range(1, 8)]
    xyz = np.column_stack(vals[:3]) if rows else np.zeros((0, 3))
    quat = np.column_stack(vals[3:]) if rows else np.zeros((0, 4))
    return Trajectory(t, xyz, _yaw_of_quaternions(quat), path, "tum")


def _read_csv(path: Path) -> Trajectory:
    try:
        with path.open(encoding="utf-8", newline="") as fh:
            table = [(no, row) for no, row in enumerate(csv.reader(fh), start=1)]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise MetricsError(f"{path}: not a CSV table: {exc}") from None
    table = [(no, row) for no, row in table if row and not row[0].lstrip().startswith("#")]
    header = [h.strip() for h in table[0][1]]
    body = table[1:]
    col = {name: k for k, name in enumerate(header)}
    found = ", ".join(header)
    kind = "csv"
    if "kind" in col:
        # The simulator's truth.csv: its body rows are the trajectory.
        kind = "simulator"
        body = [(no, row) for no, row in body
                if len(row) > col["kind"] and row[col["kind"]].strip() == "body"]
        if not body:
            raise MetricsError(f"{path}: no row of kind 'body' (the robot's path)")
    time_name = "t_ns" if "t_ns" in col else "t" if "t" in col else None
    if time_name is None:
        raise MetricsError(f"{path}: no column t_ns or t (the time of each pose); found "
                           f"{found}")
    for name in ("x", "y", "z"):
        if name not in col:
            raise MetricsError(f"{path}: no column {name} (a truth trajectory needs t_ns or t, "
                               f"x, y, z); found {found}")
    quat = ("qx", "qy", "qz", "qw")
    given = [q for q in quat if q in col]
    if given and len(given) < 4:
        missing = [q for q in quat if q not in col]
        raise MetricsError(f"{path}: no column {', '.join(missing)} (a quaternion needs qx, qy, "
                           f"qz, qw); found {found}")
    rows = [row for _, row in body]
    lines = [no for no, _ in body]
    t = _times(path, rows, lines, col[time_name], time_name)
    xyz = np.column_stack([_numbers(path, rows, lines, col[n], n) for n in ("x", "y", "z")]) \
        if rows else np.zeros((0, 3))
    yaw: F64 | None = None
    if "yaw" in col:
        yaw = _numbers(path, rows, lines, col["yaw"], "yaw")
    elif given:
        q = np.column_stack([_numbers(path, rows, lines, col[n], n) for n in quat])
        yaw = _yaw_of_quaternions(q)
    return Trajectory(t, xyz, yaw, path, kind)


def read_build_path(path: Path) -> tuple[I64, F64] | None:
    """Return the times (N,) and positions (N, 3) of a build's ``path.csv``; None if absent.

    Raises
    ------
    MetricsError
        The file exists but is not ``t_ns,x,y,z`` numbers (naming line and column).
    """
    if not path.is_file():
        return None
    traj = read_trajectory(path)
    return traj.t_ns, traj.xyz_m


# ---------------------------------------------------------------- alignment

def umeyama(source_m: npt.ArrayLike, target_m: npt.ArrayLike) -> Rigid:
    """Return the rigid transform minimising the squared distances ``|R s_i + t - d_i|``.

    Umeyama's closed form (IEEE TPAMI 13(4), 1991) without scale, in 2 or 3 dimensions: the SVD
    of the cross-covariance, with the sign fix that keeps a rotation (det = +1). 2D inputs give
    a rotation about z.

    Examples
    --------
    >>> src = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> fit = umeyama(src, src @ np.array([[0.0, -1.0], [1.0, 0.0]]).T + [3.0, 4.0])
    >>> round(math.degrees(fit.yaw_rad), 6), fit.translation_m.round(6).tolist()
    (90.0, [3.0, 4.0, 0.0])
    """
    s = np.asarray(source_m, dtype=np.float64)
    d = np.asarray(target_m, dtype=np.float64)
    if s.shape != d.shape or s.ndim != 2 or s.shape[1] not in (2, 3) or len(s) < 2:
        raise ValueError(f"umeyama needs two point sets of one shape (N >= 2, 2 or 3 columns), "
                         f"got {s.shape} and {d.shape}")
    dim = s.shape[1]
    ms, md = s.mean(axis=0), d.mean(axis=0)
    cov = (d - md).T @ (s - ms) / len(s)
    u, _, vt = np.linalg.svd(cov)
    fix = np.eye(dim)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        fix[-1, -1] = -1.0
    rot = u @ fix @ vt
    t = md - rot @ ms
    if dim == 2:
        full = np.eye(3)
        full[:2, :2] = rot
        return Rigid(full, np.array([t[0], t[1], 0.0]))
    return Rigid(rot, t)


def fit_yaw(source_m: npt.ArrayLike, target_m: npt.ArrayLike) -> Rigid:
    """Return the least-squares rigid fit about the vertical: heading and x, y, z shifts.

    Umeyama's fit of the x, y coordinates (a rotation about z), and the mean z difference.
    Both frames know the vertical (gravity), so roll and pitch are not fitted: a straight path
    would leave them undetermined.
    """
    s = np.asarray(source_m, dtype=np.float64)
    d = np.asarray(target_m, dtype=np.float64)
    xy = umeyama(s[:, :2], d[:, :2])
    dz = float(np.mean(d[:, 2] - s[:, 2]))
    return Rigid(xy.rotation, np.array([xy.translation_m[0], xy.translation_m[1], dz]))


def _at(t_ns: I64, xyz_m: F64, times: I64) -> F64:
    """Return `xyz_m` linearly interpolated at `times` (inside the span of `t_ns`)."""
    tt = (t_ns - t_ns[0]).astype(np.float64)
    q = (times - t_ns[0]).astype(np.float64)
    return np.column_stack([np.interp(q, tt, xyz_m[:, k]) for k in range(3)])


def _common(truth: Trajectory, build_t: I64, build_xyz: F64) -> tuple[F64, F64]:
    """Return truth positions and the build's path at the same times (the truth's, inside)."""
    inside = (truth.t_ns >= build_t[0]) & (truth.t_ns <= build_t[-1])
    if not inside.any():
        raise MetricsError(
            f"{truth.path}: its times ({truth.t_ns[0] * 1e-9:.3f}..{truth.t_ns[-1] * 1e-9:.3f} "
            f"s) do not overlap the build's path ({build_t[0] * 1e-9:.3f}.."
            f"{build_t[-1] * 1e-9:.3f} s): is it on the log's clock?")
    return truth.xyz_m[inside], _at(build_t, build_xyz, truth.t_ns[inside])


def align_first(truth: Trajectory, build_t: I64 | None, build_xyz: F64 | None) -> Rigid:
    """Return the transform that puts the truth's first pose onto the build's start.

    The build's world frame is taken to start along the body's heading (leg odometry does, and
    so does an odometry frame by the usual ROS convention): the truth's first heading (0 when
    the file gives none) becomes 0, and its first position becomes the build's position at the
    same time (the build's first, before its path starts; the origin without a path).
    """
    yaw0 = float(truth.yaw_rad[0]) if truth.yaw_rad is not None else 0.0
    rot = Rigid.from_yaw(-yaw0, np.zeros(3))
    p0 = rot.apply(truth.xyz_m[:1])[0]
    target = np.zeros(3)
    if build_t is not None and build_xyz is not None and len(build_t):
        target = _at(build_t, build_xyz, np.clip(truth.t_ns[:1], build_t[0], build_t[-1]))[0]
    return Rigid(rot.rotation, target - p0)


def align_fit(truth: Trajectory, build_t: I64 | None, build_xyz: F64 | None
              ) -> tuple[Rigid, float, int]:
    """Return the least-squares fit of the truth onto the build's path, its RMS residual, poses.

    The build's path is interpolated at each truth time inside it (:func:`fit_yaw`).

    Raises
    ------
    MetricsError
        The build has no path (``path.csv``), the times do not overlap, or the path does not
        spread :data:`MIN_FIT_SPREAD_M` (a sensor that never moved: the heading is undetermined).
    """
    if build_t is None or build_xyz is None or len(build_t) < 2:
        raise MetricsError(f"{truth.path}: --align fit needs the build's path (path.csv, "
                           f"written by aigtool build since it exists); use --align first or "
                           f"none")
    src, dst = _common(truth, build_t, build_xyz)
    spread = float(np.sqrt(np.mean(np.sum((dst[:, :2] - dst[:, :2].mean(axis=0)) ** 2,
                                          axis=1)))) if len(dst) else 0.0
    if len(src) < 2 or spread < MIN_FIT_SPREAD_M:
        raise MetricsError(f"{truth.path}: --align fit: the build's path spreads {spread:.3f} m "
                           f"over {len(src)} common poses, under {MIN_FIT_SPREAD_M:g} m: the "
                           f"heading is undetermined; use --align first or none")
    fit = fit_yaw(src, dst)
    resid = float(np.sqrt(np.mean(np.sum((fit.apply(src) - dst) ** 2, axis=1))))
    return fit, resid, len(src)


# ---------------------------------------------------------------- --survey-transform

def parse_transform(text: str) -> Rigid:
    """Return the rigid transform of a ``--survey-transform``: ``X,Y,Z,YAW_DEG`` or a file.

    The four numbers are a translation in metres and a heading in degrees (rotation about z
    first, then the translation). Otherwise `text` names a text file holding a 4 x 4
    homogeneous matrix (16 numbers, blanks or commas, ``#`` comments), row-major, whose last row
    is 0 0 0 1 and whose rotation is orthonormal with det +1 (within 1e-6).

    Raises
    ------
    MetricsError
        Neither four numbers nor a readable matrix file; a matrix that is not rigid.
    """
    parts = text.split(",")
    if len(parts) == 4 and all(_is_number(p) for p in parts):
        x, y, z, yaw = (float(p) for p in parts)
        if not all(math.isfinite(v) for v in (x, y, z, yaw)):
            raise MetricsError(f"--survey-transform {text!r}: the numbers must be finite")
        return Rigid.from_yaw(math.radians(yaw), (x, y, z))
    path = Path(text)
    if not path.is_file():
        raise MetricsError(f"--survey-transform {text!r}: neither X,Y,Z,YAW_DEG (four numbers) "
                           f"nor an existing file with a 4x4 matrix")
    try:
        raw = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MetricsError(f"{path}: cannot read the transform: {exc}") from None
    words = [w for line in raw.splitlines() for w in
             line.split("#", 1)[0].replace(",", " ").split()]
    try:
        m = np.array([float(w) for w in words])
    except ValueError:
        raise MetricsError(f"{path}: a 4x4 transform holds 16 numbers; found "
                           f"{len(words)} words, not all numbers") from None
    if m.size != 16 or not np.all(np.isfinite(m)):
        raise MetricsError(f"{path}: a 4x4 transform holds 16 finite numbers, found {m.size}")
    m = m.reshape(4, 4)
    rot = m[:3, :3]
    if (not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
            or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6)
            or np.linalg.det(rot) < 0):
        raise MetricsError(f"{path}: not a rigid transform (the last row must be 0 0 0 1 and "
                           f"the rotation orthonormal with det +1)")
    return Rigid(rot.copy(), m[:3, 3].copy())
