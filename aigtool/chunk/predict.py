"""What a build of a log will do, before it runs: `aigtool info`'s pose and sensor section.

:func:`predict_build` reads the log as ``build`` does, chooses the pose as ``build`` does
(:func:`aigtool.build.pose_plan_for`) and runs the pipeline dry (no map): the counts it gives are
the ones the build reports, reading for reading. Beside them: the TF tree with each edge's rate,
the chain of every sensor frame to the world, and, when nothing would be mapped, the config
lines that would map something (tried the same way before they are offered). docs/frames.md.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from aigtool.chunk.columns import HEAD_FRAMES
from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.records import KIND_RANKS, LaserScan, PointCloud, Range, Record
from aigtool.ingest.table import RecordTable, Rows, of_kinds
from aigtool.robot.framepose import buffer_for
from aigtool.robot.tfbuffer import TfBuffer

__all__ = ["predict_build", "predict_records", "prediction_text"]


def _tree(buf: TfBuffer) -> list[dict[str, Any]]:
    """Return the TF edges, parents before children, each with its rate (None: static)."""
    out: list[dict[str, Any]] = []
    children: dict[str, list[str]] = {}
    for child, edge in buf.edges.items():
        children.setdefault(edge.parent, []).append(child)
    roots = sorted(f for f in buf.frames() if buf.parent_of(f) is None)

    def walk(frame: str, depth: int, seen: set[str]) -> None:
        for i, child in enumerate(sorted(children.get(frame, []))):
            if child in seen:
                continue
            seen.add(child)
            edge = buf.edges[child]
            out.append({"parent": frame, "child": child, "depth": depth,
                        "first": depth == 0 and i == 0, "static": edge.static,
                        "samples": len(edge.t), "rate_hz": edge.rate_hz(),
                        "other_parent": edge.conflicts})
            walk(child, depth + 1, seen)

    for root in roots:
        walk(root, 0, {root})
    return out


_SENSOR_KINDS = (LaserScan, PointCloud, Range)


def _sensor_frames(records: Sequence[Record]) -> dict[tuple[str, str], int]:
    """Return the (topic, frame) of every scan, cloud and range with its message count.

    A table's column parts of one topic and frame (:class:`~aigtool.ingest.table.RangeRows`)
    are counted whole, without making their records.
    """
    out: dict[tuple[str, str], int] = {}
    if isinstance(records, RecordTable):
        ranks = {KIND_RANKS[k] for k in _SENSOR_KINDS}
        counts = np.bincount(records.part, minlength=len(records.parts)).tolist()
        plain = []
        for i, (p, n) in enumerate(zip(records.parts, counts, strict=True)):
            frame = getattr(p, "frame_id", None)
            if not n or (isinstance(p, Rows) and p.rank not in ranks):
                continue
            if isinstance(p, Rows) and isinstance(frame, str):
                out[(p.source, frame)] = out.get((p.source, frame), 0) + n
            else:
                plain.append(i)
        rest: Sequence[Record] = (records.take(np.flatnonzero(np.isin(records.part, plain)))
                                  if plain else [])
    else:
        rest = records
    for _, r in of_kinds(rest, *_SENSOR_KINDS):
        key = (r.source, r.frame_id)
        out[key] = out.get(key, 0) + 1
    return out


def _dry_run(ordered: Sequence[Record], cfg: Config, log_path: Path) -> dict[str, Any]:
    """Return the pose plan and the counts of a dry pipeline run (raises IngestError)."""
    from aigtool.build import CHUNK_RECORDS, pose_plan_for
    from aigtool.pipeline import Pipeline
    from aigtool.rules import load_rules

    plan = pose_plan_for(cfg, ordered, log_path)
    pipe = Pipeline(cfg, load_rules(cfg.rules or None), pose_source=plan.source,
                    tf_buffer=plan.buffer, dry=True)
    for start in range(0, len(ordered), CHUNK_RECORDS):
        pipe.feed(ordered[start:start + CHUNK_RECORDS])
    frames = {f: pipe.chain.why_not(f) for f in sorted(pipe.unmounted_frames)} \
        if pipe.chain is not None else {f: f"frame '{f}' is not connected to "
                                           f"'{cfg.pose.body_frame}'"
                                        for f in sorted(pipe.unmounted_frames)}
    return {"source": plan.source, "why": plan.why, "chain": plan.chain,
            "sensors": {k: asdict(v) for k, v in pipe.counts.items() if v.readings},
            "unconnected": frames}


def _suggest(ordered: Sequence[Record], cfg: Config, buf: TfBuffer,
             sensors: dict[tuple[str, str], int], log_path: Path) -> str | None:
    """Return config lines that map something when `cfg` maps nothing (tried first), or None."""
    if not sensors:
        return None
    (_topic, frame), _n = max(sensors.items(), key=lambda kv: (kv[1], kv[0]))
    f = buf.norm(frame)
    if f not in buf.frames():
        return None
    up = buf.ancestors(f)
    root = up[-1]
    # the body: the child of the topmost moving edge above the sensor (a robot's base_link
    # under odom), or the root itself when nothing above the sensor moves (a fixed base)
    moving = [g for g in up[:-1] if not buf.is_static(g)]
    body = moving[-1] if moving else root
    pose = replace(cfg.pose, source="tf", world_frame=root, body_frame=body)
    try:
        trial = _dry_run(ordered, replace(cfg, pose=pose), log_path)
    except IngestError:
        return None
    if not sum(v["used"] for v in trial["sensors"].values()):
        return None
    return f'[pose]\nsource = "tf"\nworld_frame = "{root}"\nbody_frame = "{body}"\n'


def predict_build(log_path: Path, cfg: Config) -> dict[str, Any]:
    """Return what `aigtool build LOG` will do under `cfg` (JSON-able).

    Keys: ``source``, ``why`` and ``chain`` of the pose (docs/frames.md), ``error`` (the one
    line the build would stop with, else None), ``tree`` (TF edges with rates), ``frames``
    (each sensor topic's frame, its chain to the world or why it has none), ``sensors`` (the
    build's counts per sensor kind: readings, used, dropped per reason), ``suggestion`` (config
    lines that would map something, when nothing would be).

    A log the build cannot read gives its one-line reason as ``error``.
    """
    from aigtool.build import read_log

    try:
        ordered = read_log(log_path, cfg).ordered
    except IngestError as exc:
        return {**_empty(), "error": str(exc).removeprefix(f"{log_path}: ")}
    return predict_records(ordered, log_path, cfg)


def _empty() -> dict[str, Any]:
    """Return the prediction of a log with nothing in it (every key, fresh containers)."""
    return {"source": None, "why": "", "chain": None, "error": None, "tree": [], "frames": [],
            "sensors": {}, "unconnected": {}, "suggestion": None}


def predict_records(ordered: Sequence[Record], log_path: Path, cfg: Config) -> dict[str, Any]:
    """Return :func:`predict_build` of a log already read (its records in apply order)."""
    out = _empty()
    buf = buffer_for(ordered, cfg.pose, cfg.pose.source == "odometry")
    sensors = _sensor_frames(ordered)
    out["tree"] = _tree(buf)
    try:
        out.update(_dry_run(ordered, cfg, log_path))
    except IngestError as exc:
        out["error"] = str(exc).removeprefix(f"{log_path}: ")
    # a sensor's chain starts at the world (tf, odometry) or at the body (leg odometry)
    start = buf.norm(cfg.pose.world_frame if out["source"] in ("tf", "odometry")
                     else cfg.pose.body_frame)
    for (topic, frame), n in sorted(sensors.items()):
        f = buf.norm(frame)
        chain = buf.chain(start, f) if f not in HEAD_FRAMES else None
        out["frames"].append({"topic": topic, "frame": f, "messages": n, "chain": chain})
    used = sum(v["used"] for v in out["sensors"].values())
    if not used:
        out["suggestion"] = _suggest(ordered, cfg, buf, sensors, log_path)
    return out


_DROPS = (("dropped_out_of_range", "out of range"), ("dropped_no_pose", "without pose"),
          ("dropped_no_geometry", "without a sensor mount"),
          ("dropped_tf_gap", "in a TF gap"),
          ("dropped_tf_extrapolation", "outside TF's time span"))


def prediction_text(pred: dict[str, Any]) -> str:
    """Return the prediction as the text `aigtool info` prints after the log's report."""
    lines = ["TF tree" if pred["tree"] else "TF tree: none"]
    for e in pred["tree"]:
        rate = "static" if e["static"] else (f"{e['rate_hz']:.1f} Hz" if e["rate_hz"]
                                             else f"{e['samples']} sample(s)")
        if e["first"]:
            lines.append(f"  {e['parent']}")
        other = (f", {e['other_parent']:,} transform(s) naming another parent ignored"
                 if e["other_parent"] else "")
        lines.append(f"  {'   ' * e['depth']}+- {e['child']}  ({rate}{other})")
    lines.append("")
    if pred["error"]:
        lines.append(f"pose: the build would stop: {pred['error']}")
    else:
        chain = f": {' -> '.join(pred['chain'])}" if pred["chain"] else ""
        lines.append(f"pose: {pred['source']} ({pred['why']}){chain}")
    for fr in pred["frames"]:
        where = (" -> ".join(fr["chain"]) if fr["chain"] else
                 pred["unconnected"].get(fr["frame"], "on the sensor head (joint states)"
                                         if fr["frame"] in HEAD_FRAMES else
                                         "in no TF tree of the pose's frames"))
        lines.append(f"  {fr['topic']} (frame {fr['frame']}): {where}")
    lines.append("")
    lines.append("the build will use" if pred["sensors"] else "the build will use: nothing")
    for name, c in pred["sensors"].items():
        drops = ", ".join(f"{c[k]:,} {label}" for k, label in _DROPS if c.get(k))
        lines.append(f"  {name}: {c['used']:,} of {c['readings']:,} readings"
                     + (f"; dropped: {drops}" if drops else ""))
    if pred["suggestion"]:
        lines.append("")
        lines.append("nothing would be mapped; this config would map the log:")
        lines += [f"  {s}" for s in pred["suggestion"].splitlines()]
    return "\n".join(lines) + "\n"
