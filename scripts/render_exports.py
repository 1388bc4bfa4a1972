#!/usr/bin/env python3
"""Render what the Foxglove and grid_map exports hold, from the exported files alone.

The pictures of docs/exports.md. Foxglove's app needs the internet to load, which the machine
the docs were made on lacks, so these are not Foxglove or RViz screenshots: this script reads
the exported MCAP back (``mcap`` reader; the GridMap through aigtool's ROS 2 decoder) and draws
its content with matplotlib, the way the 3D panel and RViz lay it out.

    scripts/render_exports.py foxglove EXPORT.mcap OUT.png [--at SECONDS]
    scripts/render_exports.py grid_map EXPORT.mcap OUT.png
"""

from __future__ import annotations

import argparse
import base64
import json
from pathlib import Path
from typing import Any

import numpy as np


def _messages(path: Path) -> list[tuple[str, int, bytes, Any]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return [(ch.topic, m.log_time, m.data, sc)
                for sc, ch, m in make_reader(f).iter_messages(log_time_order=True)]


def _grid(msg: dict[str, Any]) -> tuple[dict[str, np.ndarray], float, tuple[float, float]]:
    data = base64.b64decode(msg["data"])
    nx, stride, row = msg["column_count"], msg["cell_stride"], msg["row_stride"]
    ny = len(data) // row
    cells = np.frombuffer(data, np.uint8).reshape(ny, row)[:, :nx * stride].reshape(ny, nx,
                                                                                   stride)
    out = {f["name"]: np.ascontiguousarray(cells[:, :, f["offset"]:f["offset"] + 4])
           .view("<f4")[:, :, 0] for f in msg["fields"]}  # [row = y, column = x]
    pos = msg["pose"]["position"]
    return out, float(msg["cell_size"]["x"]), (float(pos["x"]), float(pos["y"]))


def render_foxglove(path: Path, out: Path, at_s: float | None) -> None:
    """Draw the 3D scene at a time: the Grid's elevation surface, footholds, path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    msgs = _messages(path)
    t0 = min(t for _, t, _, _ in msgs)
    t_at = max(t for _, t, _, _ in msgs) if at_s is None else t0 + int(at_s * 1e9)
    grids = [(t, json.loads(d)) for topic, t, d, _ in msgs if topic == "/aigtool/map" and t <= t_at]
    layers, res, (x0, y0) = _grid(grids[-1][1])
    elev = layers["elevation"]
    ny, nx = elev.shape
    xs, ys = x0 + (np.arange(nx) + 0.5) * res, y0 + (np.arange(ny) + 0.5) * res
    fig = Figure(figsize=(9, 6), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    gx, gy = np.meshgrid(xs, ys)
    known = np.isfinite(elev)
    lo, hi = np.nanpercentile(elev, [1, 99]) if known.any() else (0.0, 1.0)
    sc = ax.scatter(gx[known], gy[known], elev[known], c=elev[known], cmap="turbo", vmin=lo,
                    vmax=hi, s=3, marker="s", linewidths=0)
    fig.colorbar(sc, ax=ax, shrink=0.6, label="elevation field [m]")
    spheres: dict[str, tuple[list[float], list[float]]] = {}
    for topic, t, d, _ in msgs:
        if topic == "/aigtool/footholds" and t <= t_at:
            for e in json.loads(d)["entities"]:
                for s in e["spheres"]:
                    p, c = s["pose"]["position"], s["color"]
                    spheres[e["id"]] = ([p["x"], p["y"], p["z"]], [c["r"], c["g"], c["b"]])
    if spheres:
        pts = np.array([p for p, _ in spheres.values()])
        cols = np.array([c for _, c in spheres.values()])
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=cols, s=14, depthshade=False,
                   label=f"footholds ({len(spheres)})")
    paths = [json.loads(d) for topic, t, d, _ in msgs if topic == "/aigtool/path" and t <= t_at]
    if paths:
        pts = np.array([[p["x"], p["y"], p["z"]] for p in paths[-1]["entities"][0]["lines"][0]
                        ["points"]])
        if len(pts):
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], color="#d62728", label="robot path")
    ax.set_xlabel("x [m] (odom)")
    ax.set_ylabel("y [m] (odom)")
    ax.set_zlabel("z [m]")
    span = max(nx, ny) * res
    ax.set_box_aspect((nx * res / span, ny * res / span, 0.25))
    ax.view_init(elev=35, azim=-120)
    ax.legend(loc="upper left", fontsize="small")
    ax.set_title(f"{path.name}: /aigtool/map (foxglove.Grid) at {(t_at - t0) * 1e-9:.1f} s, "
                 f"footholds, path")
    fig.savefig(out, dpi=100, metadata={"Software": None})


def render_grid_map(path: Path, out: Path) -> None:
    """Draw the last GridMap's layers as RViz's top view shows them, with grid_map's indices."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from aigtool.ingest.ros.typestore import TypeResolver
    from aigtool.report.gridmap_msg import GRID_MAP

    topic, t, data, schema = [m for m in _messages(path) if m[3].name == GRID_MAP][-1]
    msg = TypeResolver(2).resolve(GRID_MAP, schema.data.decode(), "ros2msg").store \
        .deserialize_cdr(data, GRID_MAP)
    info = msg.info
    fig = Figure(figsize=(11, 4.8), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    valid = None
    for k, (name, arr) in enumerate(zip(msg.layers, msg.data, strict=True)):
        rows, cols = arr.layout.dim[1].size, arr.layout.dim[0].size
        gm = np.asarray(arr.data, np.float32).reshape((rows, cols), order="F")  # (i, j)
        if name in msg.basic_layers:
            valid = np.isfinite(gm)
        if valid is not None:
            gm = np.where(valid, gm, np.nan)  # a cell is valid where its basic layers are
        # index (i, j) at centre + length/2 - res/2 - res*(i, j): i grows towards -x, j to -y
        xc = info.pose.position.x + info.length_x / 2 - info.resolution * (np.arange(rows) + 0.5)
        yc = info.pose.position.y + info.length_y / 2 - info.resolution * (np.arange(cols) + 0.5)
        ax = fig.add_subplot(1, 2, k + 1)
        im = ax.pcolormesh(xc, yc, gm.T, shading="nearest",
                           cmap="viridis_r" if name == "elevation" else "Blues")
        fig.colorbar(im, ax=ax, label=f"{name}" + (" [m]" if name == "elevation" else ""))
        ax.annotate("index (0, 0)", (xc[0], yc[0]), xytext=(-60, -20),
                    textcoords="offset points", arrowprops={"arrowstyle": "->"})
        ax.plot([info.pose.position.x], [info.pose.position.y], "k+", markersize=12)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m] (odom)")
        ax.set_ylabel("y [m] (odom)")
        ax.set_title(f"layer '{name}' (+: info.pose)")
    fig.suptitle(f"{path.name}: {topic} ({GRID_MAP}), {rows} x {cols} cells of "
                 f"{info.resolution:g} m, frame {msg.header.frame_id}")
    fig.savefig(out, dpi=100, metadata={"Software": None})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kind", choices=("foxglove", "grid_map"))
    ap.add_argument("export", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--at", type=float, default=None, help="seconds after the start (foxglove)")
    a = ap.parse_args()
    if a.kind == "foxglove":
        render_foxglove(a.export, a.out, a.at)
    else:
        render_grid_map(a.export, a.out)


if __name__ == "__main__":
    main()
