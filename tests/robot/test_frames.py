"""Pose from any TF chain: logs of robots that are not LAURON, built and checked against the scene.

Each log of :mod:`tests.robot.frames_logs` is written with aigtool's own writers (MCAP or a
ROS 2 bag), read back and built; the map must show the analytic scene's floor and box within a
height cell, and the counts must say what was dropped and why (docs/frames.md).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from cli_capture import run_cli

from aigtool.build import read_log, run_pipeline
from aigtool.config import load_config
from aigtool.grid.globalmap import combined_raster
from aigtool.ingest.writers import write_log
from aigtool.rules import load_rules
from tests.robot.frames_logs import BOX, BOX_H, FLOOR_Z, SCENES, Scene, height_at

FORMATS = {"tilting_unit": "ros2", "fixed_sensor": "mcap", "sibling_mount": "ros2",
           "slash_frames": "mcap", "prefixed_frames": "ros2", "tf_gap": "mcap",
           "odometry_pose": "ros2", "depth_camera": "mcap"}


def toml(config: dict[str, dict[str, object]]) -> str:
    """Return a config dict as TOML text (strings and numbers)."""
    out = []
    for table, keys in config.items():
        out.append(f"[{table}]")
        out += [f"{k} = {json.dumps(v)}" for k, v in keys.items()]
    return "\n".join(out) + "\n"


def write_scene(scene: Scene, tmp: Path, fmt: str) -> tuple[Path, Path]:
    """Return the log and the config file of a scene, written in `tmp`."""
    cfg_path = tmp / "config.toml"
    cfg_path.write_text(toml(scene.config), encoding="utf-8")
    log = tmp / ("log.mcap" if fmt == "mcap" else "log_ros2")
    write_log(scene.records, log, fmt, cfg=load_config(cfg_path))
    return log, cfg_path




def check_map(pipe, margin_m: float = 0.1) -> None:
    """Assert the map's heights against the scene, away from the box's edges (one z cell)."""
    raster = combined_raster(pipe.global_map, pipe.base_map)
    res = raster.resolution_m
    ix, iy = np.nonzero(np.isfinite(raster.elevation_m))
    assert len(ix) > 50, "too little of the scene was mapped"
    x = (raster.gx0 + ix + 0.5) * res
    y = (raster.gy0 + iy + 0.5) * res
    z = raster.elevation_m[ix, iy].astype(np.float64)
    x0, x1, y0, y1 = BOX
    near_edge = (((np.abs(x - x0) < margin_m) | (np.abs(x - x1) < margin_m))
                 & (y > y0 - margin_m) & (y < y1 + margin_m)) | \
        (((np.abs(y - y0) < margin_m) | (np.abs(y - y1) < margin_m))
         & (x > x0 - margin_m) & (x < x1 + margin_m))
    far = ~near_edge
    err = np.abs(z[far] - height_at(x[far], y[far]))
    # one height cell, and the half cell of its centre (float32 heights)
    tol = 1.5 * pipe.cfg.grid.resolution_z_m + 1e-6
    assert np.quantile(err, 0.98) <= tol, (np.quantile(err, 0.98), err.max())
    on_box = far & (height_at(x, y) > FLOOR_Z)
    assert on_box.sum() >= 5 and (~on_box & far).sum() >= 5, "floor and box both seen"
    assert np.median(z[on_box]) == pytest.approx(FLOOR_Z + BOX_H, abs=tol)


@pytest.fixture(scope="module")
def rules():
    return load_rules(None)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_scene_builds_to_its_map(name: str, tmp_path: Path, rules) -> None:
    scene = SCENES[name]()
    log, cfg_path = write_scene(scene, tmp_path, FORMATS[name])
    cfg = load_config(cfg_path)
    data = read_log(log, cfg)
    pipe = run_pipeline(data.ordered, cfg, rules)
    assert pipe.pose_source == ("odometry" if name == "odometry_pose" else "tf")
    c = pipe.counts["scanner"]
    assert c.used > 0 and c.dropped_no_geometry == 0 and c.dropped_no_pose == 0, c
    if name == "tf_gap":
        assert scene.gap_scans >= 15
        assert c.dropped_tf_gap > 0 and c.dropped_tf_gap % 1 == 0
        # every valid beam of the scans in the gap, and nothing else
        gap_beams = _gap_beams(scene)
        assert c.dropped_tf_gap == gap_beams
    else:
        assert c.dropped_tf_gap == 0
    check_map(pipe)


def _gap_beams(scene: Scene) -> int:
    from aigtool.ingest.records import LaserScan
    scans = [r for r in scene.records if isinstance(r, LaserScan)]
    t = np.array([r.t_ns for r in scans]) - 1_000_000_000
    sel = (t > 1.5e9) & (t < 2.5e9)
    return int(sum(np.isfinite(np.asarray(r.ranges_m, dtype=np.float32)).sum()
                   for r, s in zip(scans, sel, strict=True) if s))


@pytest.mark.parametrize("name", ["tilting_unit", "sibling_mount", "odometry_pose",
                                  "depth_camera", "tf_gap"])
def test_info_predicts_the_chain_and_the_used_readings(name: str, tmp_path: Path) -> None:
    scene = SCENES[name]()
    log, cfg_path = write_scene(scene, tmp_path, FORMATS[name])
    code, out, err = run_cli("info", str(log), "--config", str(cfg_path), "--json")
    assert code == 0, err
    pred = json.loads(out)["pose"]
    code, _, err = run_cli("build", str(log), "--config", str(cfg_path), "-o",
                           str(tmp_path / "out"), "-q")
    assert code == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    assert pred["source"] == summary["pose_source"]
    assert pred["chain"] == summary["pose"]["chain"]
    assert pred["sensors"]["scanner"]["used"] == summary["sensors"]["scanner"]["used"]
    assert pred["sensors"]["scanner"]["dropped_tf_gap"] == \
        summary["sensors"]["scanner"]["dropped_tf_gap"]
    code, text, _ = run_cli("info", str(log), "--config", str(cfg_path))
    assert " -> ".join(pred["chain"]) in text
    assert f"{summary['sensors']['scanner']['used']:,}" in text


def test_a_frame_in_no_tf_message_is_one_line(tmp_path: Path) -> None:
    scene = SCENES["tilting_unit"]()
    scene.config = {"pose": {"source": "tf", "world_frame": "unit_base",
                             "body_frame": "tilt_lnk"}}
    log, cfg_path = write_scene(scene, tmp_path, "mcap")
    code, out, err = run_cli("build", str(log), "--config", str(cfg_path), "-o",
                             str(tmp_path / "out"), "-q")
    assert code != 0 and not (tmp_path / "out").exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "'tilt_lnk'" in lines[0] and "no TF message" in lines[0], err
    code, out, err = run_cli("info", str(log), "--config", str(cfg_path))
    assert code == 0 and "'tilt_lnk' is in no TF message" in out


def test_a_tf_cycle_is_one_line_naming_a_frame(tmp_path: Path) -> None:
    scene = SCENES["fixed_sensor"]()
    recs = scene.records
    from tests.robot.frames_logs import T0_NS, tf
    eye = np.eye(4)
    recs[1:1] = [tf(T0_NS, "laser", "mast", eye, static=True),
                 tf(T0_NS, "mast", "post", eye, static=True)]
    log, cfg_path = write_scene(scene, tmp_path, "mcap")
    code, _, err = run_cli("build", str(log), "--config", str(cfg_path), "-o",
                           str(tmp_path / "out"), "-q")
    lines = err.strip().splitlines()
    assert code != 0 and len(lines) == 1, err
    assert "cycle" in lines[0] and any(f"'{f}'" in lines[0] for f in ("laser", "mast", "post"))


def test_a_pose_topic_without_child_frame_is_the_body_pose(rules) -> None:
    # geometry_msgs/PoseStamped decodes to an Odometry record with no child: the body's pose
    scene = SCENES["odometry_pose"]()
    from aigtool.ingest.records import Odometry
    recs = [dataclasses.replace(r, child="") if isinstance(r, Odometry) else r
            for r in scene.records]
    cfg = load_config(None)
    pipe = run_pipeline(recs, cfg, rules)
    assert pipe.pose_source == "odometry" and pipe.counts["scanner"].used > 0
    check_map(pipe)


@pytest.mark.parametrize("name", ["tilting_unit", "odometry_pose"])
def test_a_log_fed_as_it_comes_gives_the_same_map_in_any_chunks(name: str, rules) -> None:
    # aigtool live: no buffer known in advance, a reading sees the transforms before it
    from aigtool.pipeline import Pipeline
    scene = SCENES[name]()
    cfg = load_config(None)
    if scene.config:
        cfg = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose,
                                                                **scene.config["pose"]))
    source = "odometry" if name == "odometry_pose" else "tf"
    maps = []
    for size in (1, 7, len(scene.records)):
        pipe = Pipeline(cfg, rules, pose_source=source)
        for i in range(0, len(scene.records), size):
            pipe.feed(scene.records[i:i + size])
        r = combined_raster(pipe.global_map, pipe.base_map)
        maps.append((pipe.counts["scanner"], r.elevation_m.tobytes(), r.credibility.tobytes()))
    assert maps[0] == maps[1] == maps[2]
    assert maps[0][0].used > 0
    check_map(pipe)


def test_info_suggests_config_lines_that_build_when_the_defaults_map_nothing(
        tmp_path: Path) -> None:
    scene = SCENES["tilting_unit"]()
    scene.config = {}
    log, cfg_path = write_scene(scene, tmp_path, "mcap")
    code, out, err = run_cli("info", str(log), "--json")
    assert code == 0, err
    pred = json.loads(out)["pose"]
    assert pred["source"] == "legs" and not any(v["used"] for v in pred["sensors"].values())
    suggestion = pred["suggestion"]
    assert 'world_frame = "unit_base"' in suggestion and 'body_frame = "tilt_link"' in suggestion
    (tmp_path / "suggested.toml").write_text(suggestion, encoding="utf-8")
    code, _, err = run_cli("build", str(log), "--config", str(tmp_path / "suggested.toml"),
                           "-o", str(tmp_path / "out"), "-q")
    assert code == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    assert summary["sensors"]["scanner"]["used"] == 4880
    code, text, _ = run_cli("info", str(log))
    assert "this config would map the log:" in text and '  world_frame = "unit_base"' in text


def test_a_fixed_base_fed_as_it_comes_maps_the_same_in_any_chunks(rules) -> None:
    from aigtool.pipeline import Pipeline
    scene = SCENES["fixed_sensor"]()
    cfg = load_config(None)
    cfg = dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, **scene.config["pose"]))
    out = []
    for size in (1, 3, len(scene.records)):
        pipe = Pipeline(cfg, rules, pose_source="tf")
        for i in range(0, len(scene.records), size):
            pipe.feed(scene.records[i:i + size])
        r = combined_raster(pipe.global_map, pipe.base_map)
        out.append((pipe.counts["scanner"], r.elevation_m.tobytes()))
    assert out[0] == out[1] == out[2] and out[0][0].dropped_no_pose == 0
