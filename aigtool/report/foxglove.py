"""The Foxglove export: an MCAP file Foxglove opens with no plugin (docs/exports.md).

Every message is JSON (message encoding ``json``, schema encoding ``jsonschema``, the schemas
of :mod:`aigtool.report.foxglove_schemas`), on these topics:

- ``/aigtool/map``, ``foxglove.Grid``: the 2D map, FLOAT32 fields ``elevation``, ``credibility``
  and ``occupancy``; a snapshot every ``--every`` seconds, the final map at the end;
- ``/aigtool/footholds``, ``foxglove.SceneUpdate``: per decision a sphere at the foothold
  (coloured by outcome) and the extent of that leg's foot map;
- ``/aigtool/path``, ``foxglove.SceneUpdate``: the body path so far, as a line strip;
- ``/aigtool/tf``, ``foxglove.FrameTransforms``: world frame -> body frame.

The Grid's cells are row-major with rows along y (Foxglove's convention): cell ``[ix, iy]`` of
the map is at byte ``iy * row_stride + ix * cell_stride``; ``pose`` is the minimum corner of cell
``[0, 0]`` in the world frame. A never-seen cell holds NaN elevation and occupancy.

Messages are written in log-time order with the log's own clock, so that ``--with-log``
(:mod:`aigtool.report.logmessages`) plays the laser, the joints and the map together. The bytes
depend only on the inputs: no wall clock, host or random id.
"""

from __future__ import annotations

import base64
import heapq
import io
import json
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool import __version__
from aigtool.errors import OutputError
from aigtool.report import foxglove_schemas as fs
from aigtool.report.buildview import Map2D

__all__ = ["GRID_FIELDS", "OUTCOME_COLOURS", "TOPICS", "FoxgloveScene", "PoseTrack",
           "foxglove_mcap", "grid_message"]

TOPICS = {"map": "/aigtool/map", "footholds": "/aigtool/footholds", "path": "/aigtool/path",
          "tf": "/aigtool/tf"}
"""The topics of the export (key: what they carry)."""

GRID_FIELDS = ("elevation", "credibility", "occupancy")
"""The FLOAT32 fields of a Grid cell, in byte order (offsets 0, 4, 8)."""

OUTCOME_COLOURS: dict[str, tuple[float, float, float, float]] = {
    "expected": (0.17, 0.63, 0.17, 1.0),
    "collision": (0.84, 0.15, 0.16, 1.0),
    "early": (1.0, 0.5, 0.05, 1.0),
    "none": (0.5, 0.5, 0.5, 1.0),
    "unsurveyed": (0.78, 0.78, 0.78, 1.0),
    "chosen": (0.12, 0.47, 0.71, 1.0),
}
"""Sphere colours (r, g, b, a): the metrics outcomes (docs/metrics.md) when a survey is given,
else ``chosen`` / ``none``."""

SPHERE_M = 0.03
"""Diameter of a foothold's sphere, metres."""
LINE_M = 0.006
"""Thickness of the foot-map outline, metres."""
PATH_M = 0.012
"""Thickness of the path line, metres."""
PATH_COLOUR = (0.84, 0.15, 0.16, 1.0)
FOOT_MAP_COLOUR = (1.0, 0.5, 0.05, 0.9)
_ID_QUAT = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


@dataclass(frozen=True)
class PoseTrack:
    """The body pose over time: times (M,) int64 ns, positions (M, 3), quaternions (M, 4) xyzw."""

    t_ns: npt.NDArray[np.int64]
    position_m: npt.NDArray[np.float64]
    quat_xyzw: npt.NDArray[np.float64]


@dataclass
class FoxgloveScene:
    """Everything the Foxglove export writes.

    Attributes
    ----------
    final_map : Map2D
        The build's map (``map.aig``), written at `end_t_ns`.
    end_t_ns : int
        Time of the final map (the end of the log).
    world_frame, body_frame : str
        Frame ids (``pose.world_frame``, ``pose.body_frame``).
    snapshots : list of (int, Map2D)
        Maps as they stood at earlier times (a replay of the log), in time order.
    decisions : list of dict
        ``decisions.csv`` rows.
    foot_origins_xy_m : ndarray (N, 2), optional
        Minimum corner of each decision's foot map; with `foot_map_side_m` the extent.
    foot_map_side_m : float, optional
        Side of a foot map, metres.
    outcomes : sequence of str, optional
        Each decision's outcome (:data:`OUTCOME_COLOURS`), from the metrics.
    poses : PoseTrack, optional
        The body pose (a replay of the log): transforms and the path.
    path_times_ns : list of int
        When the path so far is published (it is also published at `end_t_ns`).
    """

    final_map: Map2D
    end_t_ns: int
    world_frame: str = "odom"
    body_frame: str = "base_link"
    snapshots: list[tuple[int, Map2D]] = field(default_factory=list)
    decisions: Sequence[dict[str, Any]] = ()
    foot_origins_xy_m: npt.NDArray[np.float64] | None = None
    foot_map_side_m: float | None = None
    outcomes: Sequence[str] | None = None
    poses: PoseTrack | None = None
    path_times_ns: list[int] = field(default_factory=list)


def _time(t_ns: int) -> dict[str, int]:
    t = max(int(t_ns), 0)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def _vec(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _colour(rgba: Sequence[float]) -> dict[str, float]:
    return {"r": float(rgba[0]), "g": float(rgba[1]), "b": float(rgba[2]), "a": float(rgba[3])}


def _json(obj: Any) -> bytes:
    # allow_nan=False: NaN is no JSON (Foxglove's parser would refuse the message).
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def grid_cells(m: Map2D) -> npt.NDArray[np.float32]:
    """Return the Grid's cell array (ny, nx, 3) float32: rows along y, fields of GRID_FIELDS."""
    nx, ny = m.shape
    cells = np.empty((ny, nx, len(GRID_FIELDS)), dtype="<f4")
    cells[:, :, 0] = m.elevation_m.T
    cells[:, :, 1] = m.credibility.T
    cells[:, :, 2] = m.occupancy.T
    return cells


def grid_message(m: Map2D, t_ns: int, frame: str) -> dict[str, Any]:
    """Return the ``foxglove.Grid`` message (a JSON-able dict) of the map `m` at `t_ns`.

    Examples
    --------
    >>> z = np.zeros((3, 2), np.float32)
    >>> msg = grid_message(Map2D(z, z, z, 4, -2, 0.05), 1_500_000_000, "odom")
    >>> msg["column_count"], msg["row_stride"], msg["cell_stride"], msg["pose"]["position"]
    (3, 36, 12, {'x': 0.2, 'y': -0.1, 'z': 0.0})
    """
    nx, _ = m.shape
    stride = 4 * len(GRID_FIELDS)
    x0, y0 = m.origin_xy_m
    return {
        "timestamp": _time(t_ns), "frame_id": frame,
        "pose": {"position": _vec(x0, y0, 0.0), "orientation": dict(_ID_QUAT)},
        "column_count": nx,
        "cell_size": {"x": float(m.resolution_m), "y": float(m.resolution_m)},
        "row_stride": nx * stride, "cell_stride": stride,
        "fields": [{"name": name, "offset": 4 * i, "type": fs.NUMERIC_TYPES["FLOAT32"]}
                   for i, name in enumerate(GRID_FIELDS)],
        "data": base64.b64encode(grid_cells(m).tobytes()).decode("ascii"),
    }


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _sphere_at(row: dict[str, Any]) -> tuple[float, float, float]:
    if row["foothold"] == "chosen" and _finite(row["chosen_x"], row["chosen_y"], row["chosen_z"]):
        return row["chosen_x"], row["chosen_y"], row["chosen_z"]
    z = row["nominal_z"] if math.isfinite(row["nominal_z"]) else 0.0
    return row["nominal_x"], row["nominal_y"], z


def _entity(t_ns: int, frame: str, eid: str, **parts: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"timestamp": _time(t_ns), "frame_id": frame, "id": eid,
                           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
                           "metadata": [], "spheres": [], "lines": [], "texts": []}
    out.update(parts)
    return out


def _line(kind: str, points: Iterable[Sequence[float]], thickness: float,
          rgba: Sequence[float]) -> dict[str, Any]:
    return {"type": fs.LINE_TYPES[kind],
            "pose": {"position": _vec(0, 0, 0), "orientation": dict(_ID_QUAT)},
            "thickness": thickness, "scale_invariant": False,
            "points": [_vec(*p) for p in points], "color": _colour(rgba), "colors": [],
            "indices": []}


def decision_update(i: int, row: dict[str, Any], scene: FoxgloveScene) -> dict[str, Any]:
    """Return the ``foxglove.SceneUpdate`` of decision `i` (row `row` of ``decisions.csv``)."""
    t, frame = int(row["t_ns"]), scene.world_frame
    outcome = scene.outcomes[i] if scene.outcomes is not None else row["foothold"]
    x, y, z = _sphere_at(row)
    meta = [("leg", row["leg"]), ("foothold", row["foothold"]), ("outcome", str(outcome)),
            ("cred_L", f"{row['cred_L']:.3f}"),
            ("scan_request", "true" if row["scan_request"] else "false"),
            ("defined", f"{row['n_defined']}/{row['n_cells']}")]
    sphere = {"pose": {"position": _vec(x, y, z), "orientation": dict(_ID_QUAT)},
              "size": _vec(SPHERE_M, SPHERE_M, SPHERE_M),
              "color": _colour(OUTCOME_COLOURS.get(str(outcome), OUTCOME_COLOURS["none"]))}
    entities = [_entity(t, frame, f"decision {row['index']}",
                        metadata=[{"key": k, "value": v} for k, v in meta], spheres=[sphere])]
    if scene.foot_origins_xy_m is not None and scene.foot_map_side_m is not None \
            and i < len(scene.foot_origins_xy_m):
        ox, oy = (float(v) for v in scene.foot_origins_xy_m[i])
        s = float(scene.foot_map_side_m)
        square = [(ox, oy, z), (ox + s, oy, z), (ox + s, oy + s, z), (ox, oy + s, z)]
        entities.append(_entity(t, frame, f"foot map {row['leg']}",
                                lines=[_line("LINE_LOOP", square, LINE_M, FOOT_MAP_COLOUR)]))
    return {"deletions": [], "entities": entities}


def path_update(t_ns: int, poses: PoseTrack, frame: str) -> dict[str, Any]:
    """Return the ``foxglove.SceneUpdate`` of the body path up to `t_ns` (a line strip)."""
    n = int(np.searchsorted(poses.t_ns, t_ns, side="right"))
    points = [tuple(float(v) for v in p) for p in poses.position_m[:n]]
    return {"deletions": [], "entities": [
        _entity(t_ns, frame, "robot path", lines=[_line("LINE_STRIP", points, PATH_M,
                                                        PATH_COLOUR)])]}


def transforms_message(k: int, poses: PoseTrack, parent: str, child: str) -> dict[str, Any]:
    """Return the ``foxglove.FrameTransforms`` of pose sample `k`: parent -> child."""
    q = poses.quat_xyzw[k]
    return {"transforms": [{
        "timestamp": _time(int(poses.t_ns[k])), "parent_frame_id": parent,
        "child_frame_id": child, "translation": _vec(*poses.position_m[k]),
        "rotation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}}]}


_Out = tuple[int, int, str, bytes]  # (log time, tie-break order, topic key, JSON bytes)


def _scene_messages(scene: FoxgloveScene) -> list[_Out]:
    out: list[_Out] = []
    frame = scene.world_frame
    for t, m in scene.snapshots:
        out.append((t, 0, "map", _json(grid_message(m, t, frame))))
    out.append((scene.end_t_ns, 0, "map", _json(grid_message(scene.final_map, scene.end_t_ns,
                                                             frame))))
    for i, row in enumerate(scene.decisions):
        out.append((int(row["t_ns"]), 2, "footholds", _json(decision_update(i, row, scene))))
    if scene.poses is not None and len(scene.poses.t_ns):
        for k, t in enumerate(scene.poses.t_ns):
            out.append((int(t), 1, "tf", _json(transforms_message(k, scene.poses, frame,
                                                                 scene.body_frame))))
        times = sorted({*scene.path_times_ns, scene.end_t_ns})
        for t in times:
            out.append((t, 3, "path", _json(path_update(t, scene.poses, frame))))
    out.sort(key=lambda m: (m[0], m[1]))
    return out


_SCHEMAS = {"map": fs.GRID, "footholds": fs.SCENE_UPDATE, "path": fs.SCENE_UPDATE,
            "tf": fs.FRAME_TRANSFORMS}


def foxglove_mcap(scene: FoxgloveScene, log: Iterator[Any] | None = None) -> bytes:
    """Return the bytes of the Foxglove MCAP of `scene`, merged with the messages of `log`.

    Parameters
    ----------
    scene : FoxgloveScene
        What to draw.
    log : iterator of LogMessage, optional
        The original log's messages in log-time order (:func:`aigtool.report.logmessages.
        log_messages`), copied with their schemas and channels.

    Raises
    ------
    OutputError
        A topic of the log is one of :data:`TOPICS`.
    """
    from mcap.writer import CompressionType, IndexType, Writer

    buf = io.BytesIO()
    w = Writer(buf, chunk_size=1 << 20, compression=CompressionType.ZSTD,
               index_types=IndexType.ALL, use_chunking=True, use_statistics=True,
               use_summary_offsets=True, enable_crcs=True)
    w.start(profile="", library=f"aigtool {__version__}")
    schema_ids: dict[tuple[str, str, bytes], int] = {}

    def schema_id(name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, data)
        if key not in schema_ids:
            schema_ids[key] = w.register_schema(name, encoding, data) if name else 0
        return schema_ids[key]

    ours: dict[str, int] = {}
    for key, topic in TOPICS.items():
        sch = _SCHEMAS[key]
        sid = schema_id(sch["title"], "jsonschema", fs.schema_bytes(sch))
        ours[key] = w.register_channel(topic, "json", sid)
    theirs: dict[tuple[str, str, str, bytes], int] = {}
    seq: dict[int, int] = {}
    mine = ((t, order, ours[key], data) for t, order, key, data in _scene_messages(scene))
    for t, _, cid, data in heapq.merge(mine, _log_channel_messages(log, w, schema_id, theirs),
                                       key=lambda m: (m[0], m[1])):
        n = seq.get(cid, 0)
        w.add_message(cid, log_time=t, data=data, publish_time=t, sequence=n)
        seq[cid] = n + 1
    w.finish()
    return buf.getvalue()


def _log_channel_messages(log: Iterator[Any] | None, w: Any, schema_id: Any,
                          channels: dict[tuple[str, str, str, bytes], int]
                          ) -> Iterator[tuple[int, int, int, bytes]]:
    if log is None:
        return
    taken = set(TOPICS.values())
    for msg in log:
        key = (msg.topic, msg.message_encoding, msg.schema_name, msg.schema_data)
        cid = channels.get(key)
        if cid is None:
            if msg.topic in taken:
                raise OutputError(f"the log has a topic {msg.topic} of its own, which the "
                                  f"Foxglove export writes too; it cannot merge them")
            sid = schema_id(msg.schema_name, msg.schema_encoding, msg.schema_data)
            cid = channels[key] = w.register_channel(msg.topic, msg.message_encoding, sid,
                                                     msg.metadata)
        yield msg.log_time, 4, cid, msg.data
