"""`aigtool export --format foxglove`: the MCAP read back with the mcap reader."""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_capture import run_cli

from aigtool.report.buildview import read_build
from aigtool.report.foxglove import GRID_FIELDS, TOPICS

SCHEMAS = {TOPICS["map"]: "foxglove.Grid", TOPICS["footholds"]: "foxglove.SceneUpdate",
           TOPICS["path"]: "foxglove.SceneUpdate", TOPICS["tf"]: "foxglove.FrameTransforms"}


run = run_cli


def read_mcap(path: Path) -> tuple[Any, list[tuple[Any, Any, Any]]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        messages = list(reader.iter_messages(log_time_order=True))
    return summary, messages


_JSON_TYPES = {"number": (int, float), "integer": (int,), "string": (str,), "boolean": (bool,),
               "array": (list,), "object": (dict,)}


def check_against(schema: dict[str, Any], value: Any, where: str) -> None:
    """Every key of `value` is a property of `schema`, of the declared JSON type (recursively)."""
    if "oneOf" in schema:
        assert value in [c["const"] for c in schema["oneOf"]], f"{where}: {value!r}"
        return
    kind = schema["type"]
    assert isinstance(value, _JSON_TYPES[kind]) and not (
        kind in ("number", "integer") and isinstance(value, bool)), f"{where}: {value!r}"
    if kind == "object":
        for key, v in value.items():
            assert key in schema["properties"], f"{where}: {key} is not in the schema"
            check_against(schema["properties"][key], v, f"{where}.{key}")
    elif kind == "array":
        for i, v in enumerate(value):
            check_against(schema["items"], v, f"{where}[{i}]")
    if "minimum" in schema:
        assert value >= schema["minimum"], where
    if "maximum" in schema:
        assert value <= schema["maximum"], where


def grid_layers(msg: dict[str, Any]) -> dict[str, np.ndarray]:
    """Return the Grid's FLOAT32 fields as arrays indexed [ix, iy]."""
    data = base64.b64decode(msg["data"])
    nx, stride = msg["column_count"], msg["cell_stride"]
    rows = len(data) // msg["row_stride"] if msg["row_stride"] else 0
    cells = np.frombuffer(data, dtype=np.uint8).reshape(rows, msg["row_stride"])
    out = {}
    for f in msg["fields"]:
        assert f["type"] == 7  # FLOAT32
        raw = cells[:, :nx * stride].reshape(rows, nx, stride)[:, :, f["offset"]:f["offset"] + 4]
        out[f["name"]] = np.ascontiguousarray(raw).view("<f4")[:, :, 0].T
    return out


@pytest.fixture(scope="module")
def exported(walk_build: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[Path, Path]:
    build, _ = walk_build
    out = tmp_path_factory.mktemp("fox") / "walk.mcap"
    code, stdout, stderr = run("export", str(build), "--format", "foxglove", "-o", str(out),
                               "--every", "4", "--with-log", "--quiet")
    assert code == 0, stderr
    return build, out


def test_schemas_channels_and_messages_follow_the_foxglove_schemas(exported: tuple[Path, Path]
                                                                    ) -> None:
    _, out = exported
    summary, messages = read_mcap(out)
    by_topic = {ch.topic: ch for ch in summary.channels.values()}
    for topic, name in SCHEMAS.items():
        ch = by_topic[topic]
        schema = summary.schemas[ch.schema_id]
        assert (ch.message_encoding, schema.name, schema.encoding) == ("json", name,
                                                                        "jsonschema")
        assert json.loads(schema.data)["title"] == name
    seen = set()
    for schema, channel, message in messages:
        if channel.topic in SCHEMAS:
            check_against(json.loads(schema.data), json.loads(message.data), channel.topic)
            seen.add(channel.topic)
    assert seen == set(SCHEMAS)
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times)


def test_the_final_grid_holds_the_map_of_map_aig(exported: tuple[Path, Path]) -> None:
    build, out = exported
    view = read_build(build)
    _, messages = read_mcap(out)
    grids = [json.loads(m.data) for _, ch, m in messages if ch.topic == TOPICS["map"]]
    final = grids[-1]
    nx, ny = view.elevation_m.shape
    assert final["column_count"] == nx and final["cell_stride"] == 4 * len(GRID_FIELDS)
    assert final["row_stride"] * ny == len(base64.b64decode(final["data"]))
    assert [f["name"] for f in final["fields"]] == list(GRID_FIELDS)
    pos = final["pose"]["position"]
    assert (pos["x"], pos["y"]) == pytest.approx(view.origin_xy_m)
    layers = grid_layers(final)
    np.testing.assert_array_equal(layers["elevation"], view.elevation_m)
    np.testing.assert_array_equal(layers["credibility"], view.credibility)
    np.testing.assert_array_equal(layers["occupancy"], view.occupancy)
    # One cell by hand: the highest classified cell, at byte iy * row_stride + ix * cell_stride.
    ix, iy = np.unravel_index(np.nanargmax(np.where(view.classified(), view.elevation_m,
                                                    np.nan)), view.elevation_m.shape)
    data = base64.b64decode(final["data"])
    at = iy * final["row_stride"] + ix * final["cell_stride"]
    assert np.frombuffer(data[at:at + 4], "<f4")[0] == view.elevation_m[ix, iy]
    assert np.isfinite(view.elevation_m[ix, iy])


def test_snapshots_grow_to_the_final_map_and_the_log_is_copied(exported: tuple[Path, Path],
                                                               walk_build: tuple[Path, Path]
                                                               ) -> None:
    from aigtool.config import Config
    from aigtool.report.logmessages import log_messages

    build, out = exported
    summary, messages = read_mcap(out)
    grids = [(m.log_time, json.loads(m.data)) for _, ch, m in messages
             if ch.topic == TOPICS["map"]]
    log_summary, _ = read_mcap(walk_build[1] / "parcours.mcap")
    start, end = log_summary.statistics.message_start_time, log_summary.statistics.message_end_time
    every = 4_000_000_000
    assert [t for t, _ in grids[:-1]] == list(range(start + every, end, every))
    assert grids[-1][0] == end and len(grids) >= 3  # the final map at the end of the log
    defined = [int(np.isfinite(grid_layers(g)["elevation"]).sum()) for _, g in grids]
    assert defined == sorted(defined) and defined[0] > 0
    # the log's messages, byte for byte
    original = [(m.topic, m.log_time, m.data) for m in
                log_messages(walk_build[1] / "parcours.mcap", Config())]
    copied = [(ch.topic, m.log_time, m.data) for _, ch, m in messages
              if ch.topic not in SCHEMAS]
    assert copied == original
    decisions = [m for _, ch, m in messages if ch.topic == TOPICS["footholds"]]
    assert len(decisions) == len(read_build(build).decisions) > 0
    tfs = [json.loads(m.data) for _, ch, m in messages if ch.topic == TOPICS["tf"]]
    assert tfs and tfs[0]["transforms"][0]["child_frame_id"] == "base_link"


def test_the_export_is_deterministic(exported: tuple[Path, Path], tmp_path: Path) -> None:
    build, out = exported
    again = tmp_path / "again.mcap"
    code, _, err = run("export", str(build), "--format", "foxglove", "-o", str(again),
                       "--every", "4", "--with-log", "--quiet")
    assert code == 0, err
    assert again.read_bytes() == out.read_bytes()


def test_a_replay_ends_in_the_builds_map(walk_build: tuple[Path, Path]) -> None:
    from aigtool.config import Config
    from aigtool.replay import replay_log, replay_problem
    from aigtool.rules import load_rules

    view = read_build(walk_build[0])
    cfg, rules = Config(), load_rules(None)
    assert replay_problem(view, cfg, rules) is None
    final = replay_log(view.log_path, cfg, rules, every_s=0).final_map
    m = view.map2d()
    assert (final.gx0, final.gy0) == (m.gx0, m.gy0)
    for a, b in ((final.elevation_m, m.elevation_m), (final.credibility, m.credibility),
                 (final.occupancy, m.occupancy)):
        np.testing.assert_array_equal(a, b)


def test_another_config_is_not_replayed_but_still_exported(walk_build: tuple[Path, Path],
                                                           tmp_path: Path) -> None:
    config = tmp_path / "other.toml"
    config.write_text("[grid]\ncred_min = 0.3\n")
    out = tmp_path / "x.mcap"
    code, stdout, err = run("export", str(walk_build[0]), "--format", "foxglove", "-o",
                            str(out), "--config", str(config))
    assert code == 0, err
    assert "not replayed" in err and "--config" in err
    _, messages = read_mcap(out)
    assert {ch.topic for _, ch, _ in messages} == {TOPICS["map"], TOPICS["footholds"]}


def _listing(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


@pytest.mark.parametrize("case", ["not a build", "unknown format", "exists", "bad every"])
def test_bad_input_one_line_nonzero_nothing_written(case: str, walk_build: tuple[Path, Path],
                                                    tmp_path: Path) -> None:
    build = walk_build[0]
    out = tmp_path / "out.mcap"
    args = ["export", str(build), "--format", "foxglove", "-o", str(out)]
    if case == "not a build":
        (tmp_path / "empty").mkdir()
        args[1] = str(tmp_path / "empty")
    elif case == "unknown format":
        args[3] = "rviz"
    elif case == "exists":
        out.write_bytes(b"keep me")
    else:
        args += ["--every", "-1"]
    before, before_build = _listing(tmp_path), _listing(build)
    code, stdout, err = run(*args)
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), err
    assert _listing(tmp_path) == before and _listing(build) == before_build
    if case == "exists":
        assert out.read_bytes() == b"keep me"
