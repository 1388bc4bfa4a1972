"""Surveyed terrain: read a survey file into points, and rasterise it on a map's grid.

A survey is the terrain as a surveyor delivers it, in the map's world frame ``odom`` (z up):

- a point cloud or mesh that open3d reads (``.ply``, ``.pcd``, ``.xyz``, ``.xyzn``, ``.xyzrgb``,
  ``.pts``; meshes ``.ply``, ``.obj``, ``.stl``, ``.off``, ``.gltf``, ``.glb``); a mesh is
  sampled on its triangles at half the raster resolution, so large triangles still cover
  every cell;
- a CSV table with columns ``x, y, z`` (pandas; other columns are ignored);
- a LAS/LAZ file (laspy; lazrs for LAZ). When the points are classified (any class other than 0
  "never classified" and 1 "unclassified"), only ground points (class 2) are kept, otherwise all.
  Coordinates are converted to metres from the units the file's CRS states: the GeoTIFF keys
  ``ProjLinearUnitsGeoKey`` (3076) and ``VerticalUnitsGeoKey`` (4099), or the last ``UNIT`` of a
  WKT CRS record. A file without a CRS is taken as metres, and :attr:`Survey.units` says so.

Rasterising (:func:`rasterise_survey`) puts each point into the grid cell ``floor(x / res)``,
``floor(y / res)`` -- the map's cells -- and gives each cell the median height of its points;
cells without points are NaN. The median ignores the odd stray point and, at a step edge, takes
the height of the majority of the cell.

open3d (about 1-2 s to import) and laspy are imported only when a file of theirs is read.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.errors import SurveyError

__all__ = ["POINT_CLOUD_SUFFIXES", "MESH_SUFFIXES", "Survey", "SurveyError", "las_units_m",
           "rasterise_survey", "read_survey", "survey_cells"]

F64 = npt.NDArray[np.float64]

POINT_CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".gltf", ".glb")
LAS_SUFFIXES = (".las", ".laz")
CSV_SUFFIXES = (".csv", ".txt")

MAX_MESH_SAMPLES = 20_000_000
"""Refuse to sample a mesh into more points than this (about 480 MB of float64)."""

# EPSG linear unit codes -> metres per unit (the ones LAS files use in practice).
_EPSG_UNITS_M: dict[int, tuple[str, float]] = {
    9001: ("metre", 1.0),
    9002: ("international foot", 0.3048),
    9003: ("US survey foot", 1200.0 / 3937.0),
    9005: ("Clarke's foot", 0.3047972654),
    9036: ("kilometre", 1000.0),
    9096: ("yard", 0.9144),
}
_GEOKEY_PROJ_LINEAR_UNITS = 3076
_GEOKEY_VERTICAL_UNITS = 4099
_GEOKEY_USER_DEFINED = 32767


@dataclass(frozen=True)
class Survey:
    """Surveyed terrain points.

    Attributes
    ----------
    points_m : ndarray, shape (N, 3), float64
        Surface points x, y, z in metres, world frame ``odom`` (z up); N >= 1, all finite.
    path : Path
        The file they were read from.
    kind : str
        ``"point cloud"``, ``"mesh"``, ``"csv"`` or ``"las"``.
    units : str
        How the coordinates were turned into metres (e.g. ``"metres (assumed: the file states
        no units)"`` or ``"international foot (GeoKey 3076), converted to metres"``).
    n_read : int
        Points (or mesh vertices) in the file, before ground filtering or mesh sampling.
    """

    points_m: F64
    path: Path
    kind: str
    units: str
    n_read: int


# ---------------------------------------------------------------- reading

def read_survey(path: str | Path, *, sample_spacing_m: float = 0.025) -> Survey:
    """Return the survey points in the file at `path` (format from the suffix, see the module).

    Parameters
    ----------
    path : path
        The survey file.
    sample_spacing_m : float
        For meshes: the largest distance between sample points on a triangle (use half the
        map's resolution), > 0.

    Raises
    ------
    SurveyError
        The file is missing, of an unknown kind, malformed, holds no finite point, or states
        units aigtool does not know; the one-line message names the file.
    """
    path = Path(path)
    if not (math.isfinite(sample_spacing_m) and sample_spacing_m > 0):
        raise ValueError(f"sample_spacing_m must be > 0, got {sample_spacing_m!r}")
    if not path.exists():
        raise SurveyError(f"{path}: no such survey file")
    if path.is_dir():
        raise SurveyError(f"{path}: is a directory, expected a survey file")
    suffix = path.suffix.lower()
    if suffix in LAS_SUFFIXES:
        survey = _read_las(path)
    elif suffix in CSV_SUFFIXES:
        survey = _read_csv(path)
    elif suffix in POINT_CLOUD_SUFFIXES or suffix in MESH_SUFFIXES:
        survey = _read_open3d(path, suffix, sample_spacing_m)
    else:
        known = sorted(set(POINT_CLOUD_SUFFIXES + MESH_SUFFIXES + LAS_SUFFIXES + CSV_SUFFIXES))
        raise SurveyError(f"{path}: unknown survey format '{suffix or '(no suffix)'}'; expected "
                          f"one of {', '.join(known)}")
    pts = survey.points_m
    finite = np.isfinite(pts).all(axis=1)
    if not finite.any():
        raise SurveyError(f"{path}: no finite survey point ({survey.n_read} read)")
    if not finite.all():
        survey = Survey(np.ascontiguousarray(pts[finite]), survey.path, survey.kind,
                        survey.units, survey.n_read)
    return survey


def _read_csv(path: Path) -> Survey:
    import pandas as pd

    try:
        frame = pd.read_csv(path, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError,
            OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SurveyError(f"{path}: not a CSV table with columns x,y,z: {first}") from None
    columns = {str(c).strip().lower(): c for c in frame.columns}
    missing = [c for c in ("x", "y", "z") if c not in columns]
    if missing:
        found = ", ".join(str(c) for c in frame.columns) or "none"
        raise SurveyError(f"{path}: expected columns x, y, z in the header line, found {found}")
    out = np.empty((len(frame), 3), dtype=np.float64)
    for k, name in enumerate(("x", "y", "z")):
        col = pd.to_numeric(frame[columns[name]], errors="coerce")
        bad = col.isna() & frame[columns[name]].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise SurveyError(f"{path}: line {row + 2}, column {name}: expected a number, found "
                              f"{frame[columns[name]].iloc[row]!r}")
        out[:, k] = col.to_numpy(dtype=np.float64)
    if len(out) == 0:
        raise SurveyError(f"{path}: the CSV table has a header but no points")
    return Survey(out, path, "csv", "metres (assumed: CSV states no units)", len(out))


def _read_open3d(path: Path, suffix: str, spacing_m: float) -> Survey:
    if suffix == ".ply":
        # open3d's PLY reader prints its own complaint to stderr and returns nothing; checking
        # the magic bytes first gives the user one clean line instead.
        with path.open("rb") as fh:
            head = fh.read(4)
        if head not in (b"ply\n", b"ply\r"):
            raise SurveyError(f"{path}: not a PLY file: expected 'ply' at byte 0, found "
                              f"{head!r}")
    import open3d as o3d

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        if suffix in MESH_SUFFIXES:
            mesh = o3d.io.read_triangle_mesh(str(path))
            vertices = np.asarray(mesh.vertices, dtype=np.float64)
            triangles = np.asarray(mesh.triangles, dtype=np.int64)
            if len(triangles):
                points = sample_mesh(vertices, triangles, spacing_m, source=path)
                return Survey(points, path, "mesh", "metres (assumed: the file states no units)",
                              len(vertices))
        if suffix in POINT_CLOUD_SUFFIXES:
            cloud = o3d.io.read_point_cloud(str(path))
            points = np.asarray(cloud.points, dtype=np.float64).reshape(-1, 3)
        else:
            points = vertices
    if len(points) == 0:
        raise SurveyError(f"{path}: no points could be read (empty or malformed "
                          f"{suffix.lstrip('.').upper()} file)")
    return Survey(np.ascontiguousarray(points), path, "point cloud",
                  "metres (assumed: the file states no units)", len(points))


def sample_mesh(vertices_m: npt.ArrayLike, triangles: npt.ArrayLike, spacing_m: float, *,
                source: str | Path = "mesh") -> F64:
    """Return points on the triangles of a mesh, at most `spacing_m` apart, and its vertices.

    Deterministic: each triangle is cut into ``k x k`` similar sub-triangles (``k = ceil(longest
    edge / spacing_m)``) whose corners are the samples.

    Parameters
    ----------
    vertices_m : array_like, shape (V, 3), float
        Vertex positions in metres.
    triangles : array_like, shape (T, 3), int
        Vertex indices of each triangle.
    spacing_m : float
        Largest spacing of the samples along an edge, > 0.
    source : str or Path
        Named in error messages.

    Returns
    -------
    ndarray, shape (M, 3), float64
        The vertices followed by the samples of every triangle (duplicates on shared edges are
        harmless to a median).

    Raises
    ------
    SurveyError
        A triangle refers to a missing vertex, or the mesh would need more than
        ``MAX_MESH_SAMPLES`` samples.
    """
    v = np.asarray(vertices_m, dtype=np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(tri) and (tri.min() < 0 or tri.max() >= len(v)):
        raise SurveyError(f"{source}: a triangle refers to vertex {int(tri.max())}, but the mesh "
                          f"has {len(v)} vertices")
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    longest = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                               np.linalg.norm(a - c, axis=1)]), axis=0) if len(tri) else \
        np.zeros(0)
    ok = np.isfinite(longest)
    k = np.ones(len(tri), dtype=np.int64)
    k[ok] = np.maximum(1, np.ceil(longest[ok] / spacing_m)).astype(np.int64)
    total = int(((k + 1) * (k + 2) // 2).sum())
    if total > MAX_MESH_SAMPLES:
        raise SurveyError(f"{source}: sampling the mesh every {spacing_m} m needs {total} points, "
                          f"more than {MAX_MESH_SAMPLES}")
    parts = [v]
    for kk in np.unique(k).tolist():
        sel = np.flatnonzero(k == kk)
        i, j = np.meshgrid(np.arange(kk + 1), np.arange(kk + 1), indexing="ij")
        keep = (i + j) <= kk
        u = (i[keep] / kk)[None, :, None]
        w = (j[keep] / kk)[None, :, None]
        pa, pb, pc = a[sel][:, None, :], b[sel][:, None, :], c[sel][:, None, :]
        parts.append((pa + u * (pb - pa) + w * (pc - pa)).reshape(-1, 3))
    return np.ascontiguousarray(np.concatenate(parts))


def _read_las(path: Path) -> Survey:
    try:
        import laspy
    except ImportError:  # pragma: no cover - the survey extra is installed in development
        raise SurveyError(f"{path}: reading LAS/LAZ needs laspy (and lazrs for LAZ): "
                          f"pip install 'aigtool[survey]'") from None
    try:
        las = laspy.read(path)
    except (laspy.errors.LaspyException, OSError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SurveyError(f"{path}: not a readable LAS/LAZ file: {first}") from None
    n_read = int(len(las.points))
    xyz = np.stack([np.asarray(las.x, dtype=np.float64), np.asarray(las.y, dtype=np.float64),
                    np.asarray(las.z, dtype=np.float64)], axis=1)
    cls = np.asarray(las.classification, dtype=np.int64)
    classified = bool(((cls != 0) & (cls != 1)).any()) if n_read else False
    note = ""
    if classified:
        ground = cls == 2
        if not ground.any():
            raise SurveyError(f"{path}: the points are classified but none is ground (class 2)")
        xyz = xyz[ground]
        note = f"; {int(ground.sum())} of {n_read} points are ground (class 2)"
    if len(xyz) == 0:
        raise SurveyError(f"{path}: the LAS file holds no points")
    xy_m, z_m, units = las_units_m(las.header, source=path)
    xyz[:, :2] *= xy_m
    xyz[:, 2] *= z_m
    return Survey(np.ascontiguousarray(xyz), path, "las", units + note, n_read)


def _unit_from_epsg(code: int, key: int, source: Path | str) -> tuple[str, float]:
    if code not in _EPSG_UNITS_M:
        raise SurveyError(f"{source}: GeoKey {key} gives linear unit EPSG {code}, which aigtool "
                          f"does not know (known: "
                          f"{', '.join(f'{c} {n}' for c, (n, _) in _EPSG_UNITS_M.items())})")
    return _EPSG_UNITS_M[code]


_WKT_UNIT = re.compile(r'UNIT\s*\[\s*"([^"]*)"\s*,\s*([0-9.eE+-]+)')


def las_units_m(header: Any, *, source: str | Path = "LAS file") -> tuple[float, float, str]:
    """Return metres per unit of a LAS header's x/y and z coordinates, and how that was found.

    Looks at the GeoTIFF key directory (``ProjLinearUnitsGeoKey`` 3076 for x/y,
    ``VerticalUnitsGeoKey`` 4099 for z, which defaults to the x/y unit), then at a WKT CRS
    record (the last ``UNIT[...]`` of the horizontal part, and of a ``VERT_CS`` for z). Without
    either, metres are assumed.

    Parameters
    ----------
    header : laspy.LasHeader
        The header, whose ``vlrs`` are inspected.
    source : str or Path
        Named in error messages.

    Returns
    -------
    (xy_m_per_unit, z_m_per_unit, note) : (float, float, str)

    Raises
    ------
    SurveyError
        The CRS names a unit aigtool does not know.
    """
    xy: tuple[str, float] | None = None
    z: tuple[str, float] | None = None
    how = ""
    for vlr in getattr(header, "vlrs", []):
        keys = getattr(vlr, "geo_keys", None)
        if keys is None:
            continue
        for key in keys:
            code = int(key.value_offset)
            if int(key.tiff_tag_location) != 0 or code == _GEOKEY_USER_DEFINED:
                continue
            if int(key.id) == _GEOKEY_PROJ_LINEAR_UNITS:
                xy = _unit_from_epsg(code, _GEOKEY_PROJ_LINEAR_UNITS, source)
            elif int(key.id) == _GEOKEY_VERTICAL_UNITS:
                z = _unit_from_epsg(code, _GEOKEY_VERTICAL_UNITS, source)
        if xy is not None:
            how = "GeoKey 3076" + (", 4099" if z is not None else "")
            break
    if xy is None:
        for vlr in getattr(header, "vlrs", []):
            wkt = getattr(vlr, "string", None)
            if not isinstance(wkt, str) or "UNIT" not in wkt:
                continue
            horizontal, _, vertical = wkt.partition("VERT_CS")
            units = _WKT_UNIT.findall(horizontal)
            if units:
                name, factor = units[-1]
                xy = (name, float(factor))
                how = "WKT CRS"
            vunits = _WKT_UNIT.findall(vertical)
            if vunits:
                z = (vunits[-1][0], float(vunits[-1][1]))
            if xy is not None:
                break
    if xy is None:
        return 1.0, 1.0, "metres (assumed: the file has no CRS stating its units)"
    if not (math.isfinite(xy[1]) and xy[1] > 0):
        raise SurveyError(f"{source}: the CRS gives unit '{xy[0]}' a factor of {xy[1]} m")
    z_note = ""
    if z is None:
        z = xy
        z_note = " (z: no vertical unit stated, taken as the horizontal one)"
    note = f"x, y in {xy[0]}, z in {z[0]} ({how}){z_note}, converted to metres"
    if xy[1] == 1.0 and z[1] == 1.0:
        note = f"metres ({how})"
    return xy[1], z[1], note


# ---------------------------------------------------------------- rasterising

def survey_cells(points_m: npt.ArrayLike, resolution_m: float
                 ) -> tuple[npt.NDArray[np.int64], F64]:
    """Return the occupied grid cells of the points and the median height in each.

    Parameters
    ----------
    points_m : array_like, shape (N, 3), float
        Points x, y, z in metres, world frame.
    resolution_m : float
        Cell side in metres, > 0; cell ``(gx, gy)`` covers ``[gx * res, (gx + 1) * res)`` in x.

    Returns
    -------
    cells : ndarray, shape (C, 2), int64
        Cell indices (gx, gy), sorted by gx then gy, unique.
    median_z_m : ndarray, shape (C,), float64
        Median z of the points in each cell (the mean of the two middle ones for an even count).
    """
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resolution_m must be > 0, got {resolution_m!r}")
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        return np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    g = np.floor(pts[:, :2] / resolution_m).astype(np.int64)
    z = pts[:, 2]
    order = np.lexsort((z, g[:, 1], g[:, 0]))
    g, z = g[order], z[order]
    new = np.ones(len(g), dtype=np.bool_)
    new[1:] = (g[1:] != g[:-1]).any(axis=1)
    start = np.flatnonzero(new)
    count = np.diff(np.append(start, len(g)))
    lo = start + (count - 1) // 2
    hi = start + count // 2
    return g[start], 0.5 * (z[lo] + z[hi])


def rasterise_survey(points_m: npt.ArrayLike, resolution_m: float, gx0: int, gy0: int,
                     bx: int, by: int) -> F64:
    """Return the survey's median surface height in each cell of a box of the map's grid.

    Parameters
    ----------
    points_m : array_like, shape (N, 3), float
        Survey points x, y, z in metres, world frame ``odom``.
    resolution_m : float
        The map's cell side in metres.
    gx0, gy0 : int
        Cell index of element [0, 0] (the map raster's ``gx0``, ``gy0``).
    bx, by : int
        Size of the box in cells, >= 0.

    Returns
    -------
    ndarray, shape (bx, by), float64
        Indexed [x, y]; world z in metres; NaN where no point falls into the cell.
    """
    if bx < 0 or by < 0:
        raise ValueError(f"box size must be >= 0, got ({bx}, {by})")
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    # Points outside the box cannot matter: drop them before sorting (a real survey may be
    # kilometres wide around a walk of a few metres).
    with np.errstate(invalid="ignore"):
        gxy = np.floor(pts[:, :2] / resolution_m)
        inside = ((gxy[:, 0] >= gx0) & (gxy[:, 0] < gx0 + bx) & (gxy[:, 1] >= gy0)
                  & (gxy[:, 1] < gy0 + by))
    out = np.full((bx, by), np.nan, dtype=np.float64)
    cells, z = survey_cells(pts[inside], resolution_m)
    if len(cells):
        ix, iy = cells[:, 0] - gx0, cells[:, 1] - gy0
        ok = (ix >= 0) & (ix < bx) & (iy >= 0) & (iy < by)
        out[ix[ok], iy[ok]] = z[ok]
    return out
