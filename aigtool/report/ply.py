"""PLY exports: the 3D base map as a point cloud, the 2D elevation map as a surface mesh.

Both files are binary little-endian PLY in the build's world frame (``pose.world_frame``,
``odom`` by default; metres, z up), named in the header's comment, with vertex positions as
``double`` and per-vertex ``float`` properties, and deterministic bytes (no time stamps or host
names).

- :func:`write_voxels_ply` writes, with numpy, the point cloud open3d's tensor API would write
  (``double`` x, y, z, then ``float occupancy`` and ``float credibility``); importing open3d
  would cost a build about two seconds. A test reads it back with open3d.
- :func:`write_elevation_mesh_ply` writes the PLY by hand with numpy, because open3d cannot:
  ``o3d.t.io.write_triangle_mesh`` (open3d 0.20) silently drops custom vertex attributes and
  keeps only positions, normals, colours and texture coordinates. The file is standard PLY that
  open3d, MeshLab and CloudCompare read (a test reads it back with open3d). The mesh tells the
  three states of a cell apart: a cell never seen has no vertex; a cell seen but not yet
  credible (``cred < cred_min``) has ``classified`` 0 and the colour :data:`NOT_CREDIBLE_RGB`;
  a classified cell has ``classified`` 1 and a grey by its credibility (docs/pipeline.md).

"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.report.files import write_bytes_atomic
from aigtool.report.maparrays import check_map2d

# Grey level of a mesh vertex: credibility 0 -> 230 (light), 1 -> 30 (dark), "darker = more
# credible" as in the paper's Fig. 3; never white.
_GREY_AT_CRED0 = 230.0
_GREY_AT_CRED1 = 30.0

NOT_CREDIBLE_RGB = (230, 159, 0)
"""Colour of a mesh vertex seen but not yet credible (orange, outside the grey ramp)."""

_VERTEX_DTYPE = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("credibility", "<f4"),
                          ("classified", "u1"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
_FACE_DTYPE = np.dtype([("n", "u1"), ("v0", "<i4"), ("v1", "<i4"), ("v2", "<i4")])


def _check_voxels(centers_m: npt.ArrayLike, occupancy: npt.ArrayLike,
                  credibility: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centers = np.asarray(centers_m, dtype=np.float64)
    if centers.ndim != 2 or centers.shape[1] != 3:
        raise ValueError(f"centers_m must have shape (N, 3), got {centers.shape}")
    n = centers.shape[0]
    occ = np.asarray(occupancy, dtype=np.float32)
    cred = np.asarray(credibility, dtype=np.float32)
    for label, arr in (("occupancy", occ), ("credibility", cred)):
        if arr.shape != (n,):
            raise ValueError(f"{label} must have shape ({n},) like centers_m, got {arr.shape}")
    if not np.all(np.isfinite(centers)):
        raise ValueError("centers_m must be finite")
    return centers, occ, cred


def _frame_word(frame: str) -> str:
    # A PLY comment is one line of words: a frame id with blanks would end it or split it.
    word = "_".join(str(frame).split())
    return word or "odom"


def _header(comment: str, n_vertices: int, vertex_props: list[tuple[str, str]],
            n_faces: int | None = None) -> bytes:
    lines = ["ply", "format binary_little_endian 1.0", f"comment {comment}",
             f"element vertex {n_vertices}"]
    lines += [f"property {typ} {name}" for typ, name in vertex_props]
    if n_faces is not None:
        lines += [f"element face {n_faces}", "property list uchar int vertex_indices"]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


_VOXEL_DTYPE = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("occupancy", "<f4"),
                         ("credibility", "<f4")])
_VOXEL_PROPS = [("double", "x"), ("double", "y"), ("double", "z"), ("float", "occupancy"),
                ("float", "credibility")]


def voxels_ply_bytes(centers_m: npt.ArrayLike, occupancy: npt.ArrayLike,
                     credibility: npt.ArrayLike, *, frame: str = "odom") -> bytes:
    """Return the binary PLY of base-map cells with their occupancy and credibility.

    The layout is the one open3d's tensor API writes for a point cloud with ``occupancy`` and
    ``credibility`` attributes (``double`` positions, ``float`` properties, in that order), so
    open3d, MeshLab and CloudCompare read it as such (tested).
    """
    centers, occ, cred = _check_voxels(centers_m, occupancy, credibility)
    records = np.empty(centers.shape[0], dtype=_VOXEL_DTYPE)
    records["x"], records["y"], records["z"] = centers[:, 0], centers[:, 1], centers[:, 2]
    records["occupancy"], records["credibility"] = occ, cred
    comment = (f"aigtool base-map cells: cell centres in {_frame_word(frame)} (m), occupancy and "
               "credibility in [0, 1]" if len(records) else "aigtool base-map cells (none)")
    return _header(comment, len(records), _VOXEL_PROPS) + records.tobytes()


def write_voxels_ply(path: str | os.PathLike[str], centers_m: npt.ArrayLike,
                     occupancy: npt.ArrayLike, credibility: npt.ArrayLike, *,
                     frame: str = "odom", force: bool = False) -> Path:
    """Return `path` after writing base-map cells as a PLY point cloud with their occ and cred.

    Written with numpy rather than open3d: importing open3d costs a build about two seconds
    (it pulls in its plotting stack), and the file is the same point cloud open3d writes.

    Parameters
    ----------
    path : path
        The PLY file to write (atomically, see :func:`aigtool.report.files.write_bytes_atomic`).
    centers_m : array_like, shape (N, 3), float
        Cell centres in metres, world frame `frame`; written as ``double x, y, z``.
    occupancy : array_like, shape (N,), float
        Occupancy in [0, 1] of each cell; written as vertex property ``float occupancy``.
    credibility : array_like, shape (N,), float
        Credibility in [0, 1] of each cell; written as vertex property ``float credibility``.
    frame : str
        The world frame's name, for the header's comment.
    force : bool
        Replace an existing file.

    Raises
    ------
    ValueError
        Bad shapes or non-finite centres.
    OutputError
        The file exists without `force`, or cannot be written.
    """
    return write_bytes_atomic(path, voxels_ply_bytes(centers_m, occupancy, credibility,
                                                     frame=frame), force)


def elevation_mesh_arrays(elevation_m: npt.ArrayLike, cred: npt.ArrayLike, *,
                          origin_xy_m: Any, resolution_m: float
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the vertices, credibilities and triangles of the elevation surface mesh.

    Parameters
    ----------
    elevation_m : array_like, shape (nx, ny), float
        Elevation in metres (world frame) of each cell, indexed ``[ix, iy]``; NaN =
        undefined.
    cred : array_like, shape (nx, ny), float
        Credibility in [0, 1] of each cell.
    origin_xy_m : (float, float)
        World x, y in metres of the minimum corner of cell ``[0, 0]``.
    resolution_m : float
        Cell side in metres.

    Returns
    -------
    vertices_m : numpy.ndarray, shape (V, 3), float64
        One vertex per defined (finite) cell, at the cell centre ``(x0 + (ix + 0.5) * res,
        y0 + (iy + 0.5) * res, elevation)``, in C order of ``[ix, iy]``.
    vertex_cred : numpy.ndarray, shape (V,), float32
        The credibility of each vertex's cell.
    triangles : numpy.ndarray, shape (T, 3), int32
        Two triangles per 2 x 2 block of defined cells ``a = [ix, iy]``, ``b = [ix + 1, iy]``,
        ``c = [ix + 1, iy + 1]``, ``d = [ix, iy + 1]``: ``(a, b, c)`` and ``(a, c, d)``,
        counter-clockwise seen from above (normals point up). Blocks in C order of ``[ix, iy]``.
    """
    elev, cr, origin = check_map2d(elevation_m, cred, origin_xy_m, resolution_m,
                                   cred_dtype=np.float32)
    defined = np.isfinite(elev)
    ix, iy = np.nonzero(defined)  # C order: ix major, iy minor
    vertices = np.column_stack([origin[0] + (ix + 0.5) * resolution_m,
                                origin[1] + (iy + 0.5) * resolution_m,
                                elev[ix, iy]])
    vertex_index = np.full(elev.shape, -1, dtype=np.int64)
    vertex_index[ix, iy] = np.arange(ix.size)
    block = defined[:-1, :-1] & defined[1:, :-1] & defined[1:, 1:] & defined[:-1, 1:]
    bx, by = np.nonzero(block)
    a = vertex_index[bx, by]
    b = vertex_index[bx + 1, by]
    c = vertex_index[bx + 1, by + 1]
    d = vertex_index[bx, by + 1]
    # Interleave so that the two triangles of a block are adjacent in the file.
    triangles = np.stack([np.column_stack([a, b, c]), np.column_stack([a, c, d])], axis=1)
    return vertices, cr[ix, iy], triangles.reshape(-1, 3).astype(np.int32)


def elevation_mesh_ply_bytes(elevation_m: npt.ArrayLike, cred: npt.ArrayLike, *,
                             origin_xy_m: Any, resolution_m: float, cred_min: float = 0.0,
                             frame: str = "odom") -> bytes:
    """Return the binary PLY bytes of the elevation mesh (see :func:`write_elevation_mesh_ply`)."""
    if not (0.0 <= cred_min <= 1.0):
        raise ValueError(f"cred_min must be in [0, 1], got {cred_min!r}")
    vertices, vcred, triangles = elevation_mesh_arrays(
        elevation_m, cred, origin_xy_m=origin_xy_m, resolution_m=resolution_m)
    records = np.empty(vertices.shape[0], dtype=_VERTEX_DTYPE)
    records["x"], records["y"], records["z"] = vertices.T
    records["credibility"] = vcred
    classified = vcred.astype(np.float64) >= cred_min  # NaN credibility: not credible
    records["classified"] = classified
    grey_f = _GREY_AT_CRED0 + (_GREY_AT_CRED1 - _GREY_AT_CRED0) * np.clip(
        np.nan_to_num(vcred.astype(np.float64), nan=0.0), 0.0, 1.0)
    grey = np.rint(grey_f).astype(np.uint8)
    for k, channel in enumerate(("red", "green", "blue")):
        records[channel] = np.where(classified, grey, np.uint8(NOT_CREDIBLE_RGB[k]))
    faces = np.empty(triangles.shape[0], dtype=_FACE_DTYPE)
    faces["n"] = 3
    faces["v0"], faces["v1"], faces["v2"] = triangles.T
    props = [("double", "x"), ("double", "y"), ("double", "z"), ("float", "credibility"),
             ("uchar", "classified"), ("uchar", "red"), ("uchar", "green"), ("uchar", "blue")]
    header = _header(f"aigtool elevation mesh, world frame {_frame_word(frame)}, metres; vertex "
                     f"per seen cell centre (never seen: no vertex), credibility in [0, 1], "
                     f"classified 1 where credibility >= {cred_min:g} (grey, darker = more "
                     f"credible), 0 where seen but not yet credible (orange)",
                     records.shape[0], props, faces.shape[0])
    return header + records.tobytes() + faces.tobytes()


def write_elevation_mesh_ply(path: str | os.PathLike[str], elevation_m: npt.ArrayLike,
                             cred: npt.ArrayLike, *, origin_xy_m: Any, resolution_m: float,
                             cred_min: float = 0.0, frame: str = "odom",
                             force: bool = False) -> Path:
    """Return `path` after writing the 2D elevation map as a PLY surface mesh.

    A vertex per defined cell centre carrying ``float credibility``, ``uchar classified``
    (``credibility >= cred_min``) and a colour: grey for a classified cell (darker = more
    credible), :data:`NOT_CREDIBLE_RGB` for one seen but not yet credible; two triangles per
    2 x 2 block of defined cells; see
    :func:`elevation_mesh_arrays` for the exact vertex and triangle order. Binary little-endian,
    written with numpy (open3d cannot write custom vertex properties of a mesh).

    Parameters
    ----------
    path : path
        The PLY file to write (atomically).
    elevation_m : array_like, shape (nx, ny), float
        Elevation in metres (world frame `frame`) indexed ``[ix, iy]``; NaN = undefined.
    cred : array_like, shape (nx, ny), float
        Credibility in [0, 1] of each cell.
    origin_xy_m : (float, float)
        World x, y in metres of the minimum corner of cell ``[0, 0]``.
    resolution_m : float
        Cell side in metres.
    cred_min : float
        The classification threshold (the build's ``grid.cred_min``); 0 calls every seen cell
        classified.
    frame : str
        The world frame's name, for the header's comment.
    force : bool
        Replace an existing file.

    Raises
    ------
    ValueError
        Bad shapes or parameters.
    OutputError
        The file exists without `force`, or cannot be written.
    """
    data = elevation_mesh_ply_bytes(elevation_m, cred, origin_xy_m=origin_xy_m,
                                    resolution_m=resolution_m, cred_min=cred_min, frame=frame)
    return write_bytes_atomic(path, data, force)
