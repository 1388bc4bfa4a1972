"""Tests of the PLY exports, compared as header plus values (numpy parse and open3d read-back)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aigtool.errors import OutputError
from aigtool.report.ply import (
    elevation_mesh_arrays,
    write_elevation_mesh_ply,
    write_voxels_ply,
)

PLY_TYPES = {"double": "<f8", "float": "<f4", "uchar": "u1", "int": "<i4", "uint": "<u4"}


def read_ply(path: Path) -> tuple[list[str], dict[str, np.ndarray]]:
    """Return the header lines and each element as a structured array (binary LE, lists of 3)."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for line in header:
        words = line.split()
        if words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and words[1] == "list":
            # Faces: a uchar count (always 3 here) then three indices.
            elements[-1][2].extend([("n", PLY_TYPES[words[2]])]
                                   + [(f"v{i}", PLY_TYPES[words[3]]) for i in range(3)])
        elif words[0] == "property":
            elements[-1][2].append((words[2], PLY_TYPES[words[1]]))
    out, pos = {}, end
    for name, count, props in elements:
        dtype = np.dtype(props)
        out[name] = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
        pos += count * dtype.itemsize
    assert pos == len(data), "bytes left after the last element"
    return header, out


def voxel_sample() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    centers = rng.uniform(-4, 4, size=(50, 3))
    return centers, rng.random(50), rng.random(50)


# ------------------------------------------------------------------ voxels

def test_voxels_header_and_values(tmp_path: Path) -> None:
    centers, occ, cred = voxel_sample()
    path = write_voxels_ply(tmp_path / "v.ply", centers, occ, cred)
    header, elements = read_ply(path)
    assert "element vertex 50" in header
    props = [line for line in header if line.startswith("property")]
    assert props == ["property double x", "property double y", "property double z",
                     "property float occupancy", "property float credibility"]
    v = elements["vertex"]
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), centers)
    np.testing.assert_array_equal(v["occupancy"], occ.astype(np.float32))
    np.testing.assert_array_equal(v["credibility"], cred.astype(np.float32))


def test_voxels_read_back_with_open3d(tmp_path: Path) -> None:
    import open3d as o3d

    centers, occ, cred = voxel_sample()
    path = write_voxels_ply(tmp_path / "v.ply", centers, occ, cred)
    cloud = o3d.t.io.read_point_cloud(path)
    np.testing.assert_array_equal(cloud.point.positions.numpy(), centers)
    np.testing.assert_array_equal(cloud.point.occupancy.numpy().ravel(), occ.astype(np.float32))
    np.testing.assert_array_equal(cloud.point.credibility.numpy().ravel(),
                                  cred.astype(np.float32))


def test_voxels_bytes_are_deterministic(tmp_path: Path) -> None:
    centers, occ, cred = voxel_sample()
    a = write_voxels_ply(tmp_path / "a.ply", centers, occ, cred).read_bytes()
    b = write_voxels_ply(tmp_path / "b.ply", centers.copy(), occ.copy(), cred.copy()).read_bytes()
    assert a == b


def test_empty_voxel_cloud_is_a_valid_ply(tmp_path: Path) -> None:
    path = write_voxels_ply(tmp_path / "e.ply", np.zeros((0, 3)), [], [])
    header, elements = read_ply(path)
    assert "element vertex 0" in header and elements["vertex"].size == 0
    assert [line for line in header if line.startswith("property")][-2:] == [
        "property float occupancy", "property float credibility"]


def test_voxels_bad_arguments_and_existing_file(tmp_path: Path) -> None:
    centers, occ, cred = voxel_sample()
    with pytest.raises(ValueError, match=r"centers_m must have shape \(N, 3\)"):
        write_voxels_ply(tmp_path / "x.ply", centers[:, :2], occ, cred)
    with pytest.raises(ValueError, match=r"occupancy must have shape \(50,\)"):
        write_voxels_ply(tmp_path / "x.ply", centers, occ[:3], cred)
    with pytest.raises(ValueError, match=r"credibility must have shape \(50,\)"):
        write_voxels_ply(tmp_path / "x.ply", centers, occ, cred[:, None])
    bad = centers.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="centers_m must be finite"):
        write_voxels_ply(tmp_path / "x.ply", bad, occ, cred)
    (tmp_path / "x.ply").write_bytes(b"old")
    with pytest.raises(OutputError, match="exists; use --force"):
        write_voxels_ply(tmp_path / "x.ply", centers, occ, cred)
    write_voxels_ply(tmp_path / "x.ply", centers, occ, cred, force=True)
    assert (tmp_path / "x.ply").read_bytes()[:3] == b"ply"


# ------------------------------------------------------------------ elevation mesh

ORIGIN = (1.0, -2.0)
RES_M = 0.05


def mesh_sample() -> tuple[np.ndarray, np.ndarray]:
    """4 x 3 map [ix, iy] with one undefined cell [1, 1]."""
    elev = np.arange(12, dtype=np.float64).reshape(4, 3) * 0.01
    elev[1, 1] = np.nan
    cred = np.linspace(0.0, 1.0, 12).reshape(4, 3)
    return elev, cred


def test_mesh_vertices_at_defined_cell_centres_and_triangles_per_full_block() -> None:
    elev, cred = mesh_sample()
    vertices, vcred, triangles = elevation_mesh_arrays(elev, cred, origin_xy_m=ORIGIN,
                                                       resolution_m=RES_M)
    defined = [(ix, iy) for ix in range(4) for iy in range(3) if (ix, iy) != (1, 1)]
    expected = [(ORIGIN[0] + (ix + 0.5) * RES_M, ORIGIN[1] + (iy + 0.5) * RES_M, elev[ix, iy])
                for ix, iy in defined]
    np.testing.assert_allclose(vertices, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(vcred, np.array([cred[c] for c in defined], dtype=np.float32))
    # 3 x 2 blocks of 2 x 2 cells; the undefined cell [1, 1] spoils the 4 blocks touching it.
    assert triangles.shape == (2 * 2, 3) and triangles.dtype == np.int32
    # Every triangle faces up (counter-clockwise seen from above).
    p = vertices[triangles]
    normal_z = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2]
    assert np.all(normal_z > 0)


def test_full_map_has_two_triangles_per_block() -> None:
    elev = np.zeros((5, 4))
    _, _, triangles = elevation_mesh_arrays(elev, np.ones((5, 4)), origin_xy_m=(0, 0),
                                            resolution_m=1.0)
    assert triangles.shape == (2 * 4 * 3, 3)
    assert triangles.max() == 19
    # Each block's two triangles share the diagonal a-c and together use its four corners.
    assert set(triangles[0]) | set(triangles[1]) == {0, 4, 5, 1}


def test_mesh_ply_header_and_values(tmp_path: Path) -> None:
    elev, cred = mesh_sample()
    path = write_elevation_mesh_ply(tmp_path / "m.ply", elev, cred, origin_xy_m=ORIGIN,
                                    resolution_m=RES_M)
    header, elements = read_ply(path)
    assert "element vertex 11" in header and "element face 4" in header
    assert "property float credibility" in header
    assert "property list uchar int vertex_indices" in header
    vertices, vcred, triangles = elevation_mesh_arrays(elev, cred, origin_xy_m=ORIGIN,
                                                       resolution_m=RES_M)
    v, f = elements["vertex"], elements["face"]
    np.testing.assert_array_equal(np.column_stack([v["x"], v["y"], v["z"]]), vertices)
    np.testing.assert_array_equal(v["credibility"], vcred)
    assert np.all(f["n"] == 3)
    np.testing.assert_array_equal(np.column_stack([f["v0"], f["v1"], f["v2"]]), triangles)
    # Grey: darker = more credible, never white.
    order = np.argsort(vcred)
    assert np.all(np.diff(v["red"][order].astype(int)) <= 0)
    assert v["red"].max() < 255 and np.array_equal(v["red"], v["green"])


def test_mesh_read_back_with_open3d(tmp_path: Path) -> None:
    import open3d as o3d

    elev, cred = mesh_sample()
    path = write_elevation_mesh_ply(tmp_path / "m.ply", elev, cred, origin_xy_m=ORIGIN,
                                    resolution_m=RES_M)
    vertices, _, triangles = elevation_mesh_arrays(elev, cred, origin_xy_m=ORIGIN,
                                                   resolution_m=RES_M)
    mesh = o3d.io.read_triangle_mesh(path)
    np.testing.assert_allclose(np.asarray(mesh.vertices), vertices, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(mesh.triangles), triangles)
    assert np.asarray(mesh.vertex_colors).shape == (11, 3)


def test_mesh_bytes_are_deterministic(tmp_path: Path) -> None:
    elev, cred = mesh_sample()
    kw = dict(origin_xy_m=ORIGIN, resolution_m=RES_M)
    a = write_elevation_mesh_ply(tmp_path / "a.ply", elev, cred, **kw).read_bytes()  # type: ignore[arg-type]
    b = write_elevation_mesh_ply(tmp_path / "b.ply", elev.copy(), cred, **kw).read_bytes()  # type: ignore[arg-type]
    assert a == b


def test_all_undefined_map_is_an_empty_valid_mesh(tmp_path: Path) -> None:
    nan = np.full((3, 3), np.nan)
    path = write_elevation_mesh_ply(tmp_path / "e.ply", nan, np.zeros((3, 3)),
                                    origin_xy_m=(0, 0), resolution_m=0.05)
    header, elements = read_ply(path)
    assert "element vertex 0" in header and "element face 0" in header


def test_mesh_bad_arguments() -> None:
    with pytest.raises(ValueError, match="elevation_m must be a 2-D array"):
        elevation_mesh_arrays(np.zeros(3), np.zeros(3), origin_xy_m=(0, 0), resolution_m=1.0)
    with pytest.raises(ValueError, match="cred must have the shape"):
        elevation_mesh_arrays(np.zeros((2, 2)), np.zeros(3), origin_xy_m=(0, 0),
                              resolution_m=1.0)
    with pytest.raises(ValueError, match="resolution_m must be a positive"):
        elevation_mesh_arrays(np.zeros((2, 2)), np.zeros((2, 2)), origin_xy_m=(0, 0),
                              resolution_m=-1.0)
    with pytest.raises(ValueError, match="origin_xy_m must be two finite"):
        elevation_mesh_arrays(np.zeros((2, 2)), np.zeros((2, 2)), origin_xy_m=(0, 0, 0),
                              resolution_m=1.0)


def test_importing_the_module_does_not_import_open3d() -> None:
    code = "import sys, aigtool.report.ply; print('open3d' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_mesh_tells_classified_from_seen_and_names_the_frame(tmp_path: Path) -> None:
    from aigtool.report.ply import NOT_CREDIBLE_RGB

    elev, cred = mesh_sample()
    path = write_elevation_mesh_ply(tmp_path / "m.ply", elev, cred, origin_xy_m=ORIGIN,
                                    resolution_m=RES_M, cred_min=0.5, frame="unit base")
    header, elements = read_ply(path)
    assert any("world frame unit_base" in line and "credibility >= 0.5" in line
               for line in header)
    v = elements["vertex"]
    classified = v["credibility"] >= 0.5
    np.testing.assert_array_equal(v["classified"], classified.astype(np.uint8))
    weak = ~classified
    assert weak.any() and classified.any()
    assert (v["red"][weak] == NOT_CREDIBLE_RGB[0]).all()
    assert (v["blue"][weak] == NOT_CREDIBLE_RGB[2]).all()
    assert np.array_equal(v["red"][classified], v["blue"][classified])  # grey
    voxels = write_voxels_ply(tmp_path / "v.ply", *voxel_sample(), frame="map")
    assert b"cell centres in map (m)" in voxels.read_bytes()
