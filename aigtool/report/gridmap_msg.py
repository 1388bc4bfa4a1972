"""The grid_map export: ``grid_map_msgs/msg/GridMap`` (ROS 2, CDR) in an MCAP or a rosbag2 folder.

For RViz users (the grid_map_rviz_plugin) and every tool built on ANYbotics' grid_map. The
message is the ROS 2 one (grid_map's ``humble`` / ``jazzy`` / ``rolling`` branches: the
``header`` is in ``GridMap``, not in ``GridMapInfo``). docs/exports.md says how to view it.

Conventions, those of grid_map's ``GridMapRosConverter::toMessage``, ``GridMapMath`` and
``GridMapMsgHelpers``:

- ``info.pose`` is the map's centre in the world frame (identity orientation);
  ``info.length_x = nx * res``, ``info.length_y = ny * res``.
- grid_map's index ``(i, j)`` grows towards -x and -y: cell ``(0, 0)`` is the corner of largest
  x and y (``getPositionFromIndex``: position = centre + length / 2 - res / 2 - res * index).
  So grid_map's ``(i, j)`` is this map's ``[nx - 1 - i, ny - 1 - j]``.
- Each layer is a ``std_msgs/Float32MultiArray`` of the column-major Eigen matrix (rows i
  along x, columns j along y): ``layout.dim[0]`` is ``("column_index", ny, nx * ny)``,
  ``layout.dim[1]`` ``("row_index", nx, nx)``, ``data_offset`` 0, and element ``(i, j)`` at
  ``data[i + j * nx]`` (``matrixEigenCopyToMultiArrayMessage``).
- NaN marks an unknown cell, as in grid_map; ``basic_layers`` is ``["elevation"]``, so a cell is
  valid where its elevation is. ``outer_start_index = inner_start_index = 0`` (no circular
  buffer offset).

Layers: ``elevation`` (metres) and ``credibility`` ([0, 1], 0 where never seen). The CDR bytes
are written here (little-endian, ROS 2's XCDR1 plain encoding); the tests check them against
rosbags' serialiser and decode them with aigtool's own ROS 2 decoder.
"""

from __future__ import annotations

import os
import shutil
import struct
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import __version__
from aigtool.errors import OutputError
from aigtool.report.buildview import Map2D

__all__ = ["GRID_MAP", "LAYERS", "gridmap_cdr", "gridmap_definition", "gridmap_mcap",
           "layer_from_multiarray", "typestore", "write_gridmap_rosbag2"]

GRID_MAP = "grid_map_msgs/msg/GridMap"
LAYERS = ("elevation", "credibility")
"""The layers of the message, in order."""

# The fields of the two grid_map_msgs types (ROS 2); their dependencies are standard types.
_GRID_MAP_INFO_MSG = """float64 resolution
float64 length_x
float64 length_y
geometry_msgs/Pose pose
"""
_GRID_MAP_MSG = """std_msgs/Header header
GridMapInfo info
string[] layers
string[] basic_layers
std_msgs/Float32MultiArray[] data
uint16 outer_start_index
uint16 inner_start_index
"""


@cache
def typestore() -> Any:
    """Return a rosbags typestore (ROS 2 Humble) with the grid_map_msgs types registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    types = dict(get_types_from_msg(_GRID_MAP_INFO_MSG, "grid_map_msgs/msg/GridMapInfo"))
    types.update(get_types_from_msg(_GRID_MAP_MSG, GRID_MAP))
    store.register(types)
    return store


@cache
def gridmap_definition() -> tuple[str, str]:
    """Return (ros2msg definition with its dependencies, RIHS01 type hash) of GridMap."""
    store = typestore()
    text, _ = store.generate_msgdef(GRID_MAP, ros_version=2)
    return str(text), str(store.hash_rihs01(GRID_MAP))


class _Cdr:
    """A little-endian CDR writer; alignment counts from the end of the 4-byte header."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        self.buf.extend(bytes(-(len(self.buf) - 4) % n))

    def pack(self, fmt: str, *values: Any) -> None:
        # Aligned to the size of its (one) element type: "<3d" to 8, "<II" to 4.
        self.align(struct.calcsize("<" + fmt.lstrip("<0123456789")[0]))
        self.buf.extend(struct.pack(fmt, *values))

    def string(self, s: str) -> None:
        data = s.encode("utf-8") + b"\x00"
        self.pack("<I", len(data))
        self.buf.extend(data)

    def strings(self, items: Sequence[str]) -> None:
        self.pack("<I", len(items))
        for s in items:
            self.string(s)


def _multiarray(out: _Cdr, layer: npt.NDArray[Any]) -> None:
    nx, ny = layer.shape
    out.pack("<I", 2)  # layout.dim
    for label, size, stride in (("column_index", ny, nx * ny), ("row_index", nx, nx)):
        out.string(label)
        out.pack("<II", size, stride)
    out.pack("<I", 0)  # data_offset
    # grid_map's (i, j) = our [nx-1-i, ny-1-j], stored column-major: data[i + j * nx].
    values = np.ascontiguousarray(np.asarray(layer, dtype="<f4")[::-1, ::-1].T).reshape(-1)
    out.pack("<I", values.size)
    out.buf.extend(values.tobytes())


def gridmap_cdr(m: Map2D, t_ns: int, frame: str) -> bytes:
    """Return the CDR bytes of the ``grid_map_msgs/msg/GridMap`` of map `m` at `t_ns`.

    Examples
    --------
    >>> z = np.array([[1.0, 2.0], [3.0, np.nan]], np.float32)
    >>> data = gridmap_cdr(Map2D(z, z, z, 0, 0, 0.05), 2_000_000_001, "odom")
    >>> data[:4], struct.unpack_from("<iI", data, 4)
    (b'\\x00\\x01\\x00\\x00', (2, 1))
    """
    nx, ny = m.shape
    res = float(m.resolution_m)
    x0, y0 = m.origin_xy_m
    out = _Cdr()
    t = max(int(t_ns), 0)
    out.pack("<iI", t // 1_000_000_000, t % 1_000_000_000)
    out.string(frame)
    out.pack("<3d", res, nx * res, ny * res)
    out.pack("<3d", x0 + nx * res / 2.0, y0 + ny * res / 2.0, 0.0)
    out.pack("<4d", 0.0, 0.0, 0.0, 1.0)
    out.strings(LAYERS)
    out.strings(("elevation",))
    out.pack("<I", len(LAYERS))
    for layer in (m.elevation_m, m.credibility):
        _multiarray(out, layer)
    out.pack("<HH", 0, 0)
    return bytes(out.buf)


def layer_from_multiarray(layout_dims: Sequence[tuple[str, int, int]], data: npt.ArrayLike
                          ) -> npt.NDArray[np.float32]:
    """Return a layer of a GridMap message as this map's array ``[ix, iy]`` (nx, ny).

    Parameters
    ----------
    layout_dims : sequence of (label, size, stride)
        ``layout.dim`` of the layer's Float32MultiArray (column- or row-major).
    data : array_like
        Its ``data`` (``data_offset`` 0).

    Raises
    ------
    ValueError
        The layout is neither of grid_map's two, or the data does not fit it.
    """
    labels = tuple(d[0] for d in layout_dims)
    flat = np.asarray(data, dtype=np.float32)
    if labels == ("column_index", "row_index"):
        ny, nx = int(layout_dims[0][1]), int(layout_dims[1][1])
        order = "F"
    elif labels == ("row_index", "column_index"):
        nx, ny = int(layout_dims[0][1]), int(layout_dims[1][1])
        order = "C"
    else:
        raise ValueError(f"layout labels {labels} are not grid_map's")
    if flat.size != nx * ny:
        raise ValueError(f"{flat.size} values for a {nx} x {ny} layer")
    gm = flat.reshape((nx, ny), order=order)  # grid_map's (i, j)
    return np.ascontiguousarray(gm[::-1, ::-1])


def gridmap_mcap(messages: Sequence[tuple[int, bytes]], topic: str) -> bytes:
    """Return an MCAP file (profile ros2) holding the GridMap `messages` (time, CDR) on `topic`."""
    import io

    from mcap.writer import CompressionType, IndexType, Writer

    text, _ = gridmap_definition()
    buf = io.BytesIO()
    w = Writer(buf, chunk_size=1 << 20, compression=CompressionType.ZSTD,
               index_types=IndexType.ALL, use_chunking=True, use_statistics=True,
               use_summary_offsets=True, enable_crcs=True)
    w.start(profile="ros2", library=f"aigtool {__version__}")
    sid = w.register_schema(GRID_MAP, "ros2msg", text.encode())
    cid = w.register_channel(topic, "cdr", sid)
    for seq, (t, data) in enumerate(messages):
        w.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq)
    w.finish()
    return buf.getvalue()


def write_gridmap_rosbag2(path: str | os.PathLike[str], messages: Sequence[tuple[int, bytes]],
                          topic: str, *, force: bool) -> Path:
    """Return `path` after writing the GridMap `messages` as a rosbag2 folder (mcap storage).

    The folder appears complete or not at all (:func:`aigtool.report.files.atomic_output_dir`);
    an existing one is replaced only with `force`.

    Raises
    ------
    OutputError
        `path` exists without `force`, or cannot be written.
    """
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import StoragePlugin

    from aigtool.report.files import atomic_output_dir

    final = Path(path)
    text, rihs01 = gridmap_definition()
    with atomic_output_dir(final, force) as tmp:
        # rosbags names the storage file after the folder and wants a path that does not exist
        # yet: write the bag under its final name inside the temporary directory, then lift
        # its files up.
        inner = tmp / final.name
        try:
            writer = Writer(inner, version=9, storage_plugin=StoragePlugin.MCAP)
            with writer:
                conn = writer.add_connection(topic, GRID_MAP, msgdef=text, rihs01=rihs01)
                for t, data in messages:
                    writer.write(conn, t, data)
        except Exception as exc:  # noqa: BLE001 - rosbags' WriterError or an OSError
            raise OutputError(f"{final}: cannot write the rosbag2 folder: {exc}") from None
        for member in sorted(inner.iterdir()):
            shutil.move(str(member), str(tmp / member.name))
        inner.rmdir()
    return final
