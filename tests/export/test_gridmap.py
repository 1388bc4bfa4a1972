"""`aigtool export --format grid_map`: GridMap messages round-trip through the ROS 2 decoders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cli_capture import run_cli

from aigtool.report.buildview import Map2D, read_build
from aigtool.report.gridmap_msg import (
    GRID_MAP,
    gridmap_cdr,
    gridmap_definition,
    layer_from_multiarray,
    typestore,
)

run = run_cli


def decode_with_aigtool(schema_text: str, data: bytes) -> Any:
    """Decode a GridMap with aigtool's own ROS 2 decoder (the type resolved from the log)."""
    from aigtool.ingest.ros.typestore import TypeResolver

    resolved = TypeResolver(2).resolve(GRID_MAP, schema_text, "ros2msg")
    assert resolved.decodable and resolved.source == "log"
    return resolved.store.deserialize_cdr(data, GRID_MAP)


def layers_of(msg: Any) -> dict[str, np.ndarray]:
    return {name: layer_from_multiarray([(d.label, d.size, d.stride) for d in arr.layout.dim],
                                        arr.data)
            for name, arr in zip(msg.layers, msg.data, strict=True)}


def grid_map_position(msg: Any, i: int, j: int) -> tuple[float, float]:
    """grid_map's getPositionFromIndex (start index 0): centre + length/2 - res/2 - res * index."""
    info = msg.info
    res = info.resolution
    return (info.pose.position.x + info.length_x / 2 - res / 2 - res * i,
            info.pose.position.y + info.length_y / 2 - res / 2 - res * j)


def small() -> Map2D:
    rng = np.random.default_rng(3)
    elev = rng.uniform(-0.2, 0.2, (5, 3)).astype(np.float32)
    elev[1, 2] = np.nan
    cred = rng.uniform(0, 1, (5, 3)).astype(np.float32)
    return Map2D(elev, cred, np.full((5, 3), np.nan, np.float32), -7, 4, 0.05)


def test_the_bytes_are_rosbags_serialisation_of_the_same_message() -> None:
    data = gridmap_cdr(small(), 3_000_000_007, "odom")
    store = typestore()
    msg = store.deserialize_cdr(data, GRID_MAP)
    assert bytes(store.serialize_cdr(msg, GRID_MAP)) == data


def test_index_convention_and_centre_pose_follow_grid_map() -> None:
    m = small()
    text, _ = gridmap_definition()
    msg = decode_with_aigtool(text, gridmap_cdr(m, 3_000_000_007, "odom"))
    nx, ny = m.shape
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == \
        (3, 7, "odom")
    assert msg.info.resolution == 0.05
    assert (msg.info.length_x, msg.info.length_y) == pytest.approx((nx * 0.05, ny * 0.05))
    x0, y0 = m.origin_xy_m
    assert (msg.info.pose.position.x, msg.info.pose.position.y) == \
        pytest.approx((x0 + nx * 0.025, y0 + ny * 0.025))
    assert msg.info.pose.orientation.w == 1.0
    assert list(msg.layers) == ["elevation", "credibility"]
    assert list(msg.basic_layers) == ["elevation"]
    arr = msg.data[0]
    dims = [(d.label, d.size, d.stride) for d in arr.layout.dim]
    assert dims == [("column_index", ny, nx * ny), ("row_index", nx, nx)]
    assert arr.layout.data_offset == 0
    # Every grid_map index (i, j), at data[i + j * rows], is the cell at grid_map's position.
    for i in range(nx):
        for j in range(ny):
            px, py = grid_map_position(msg, i, j)
            ix, iy = int(np.floor(px / 0.05 - m.gx0)), int(np.floor(py / 0.05 - m.gy0))
            value = arr.data[i + j * nx]
            expect = m.elevation_m[ix, iy]
            assert value == expect or (np.isnan(value) and np.isnan(expect))


@pytest.fixture(scope="module")
def gm_outputs(walk_build: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory
               ) -> tuple[Path, Path, Path]:
    build = walk_build[0]
    root = tmp_path_factory.mktemp("gm")
    code, _, err = run("export", str(build), "--format", "grid_map", "-o",
                       str(root / "map.mcap"), "--every", "0", "--quiet")
    assert code == 0, err
    code, _, err = run("export", str(build), "--format", "grid_map", "-o", str(root / "bag"),
                       "--every", "5", "--quiet")
    assert code == 0, err
    return build, root / "map.mcap", root / "bag"


def test_mcap_round_trips_through_the_ros2_decoders(gm_outputs: tuple[Path, Path, Path]
                                                    ) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    build, path, _ = gm_outputs
    view = read_build(build)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        decoded = list(reader.iter_decoded_messages())
    assert len(decoded) == 1
    schema, channel, message, ref = decoded[0]
    assert (schema.name, schema.encoding, channel.message_encoding) == \
        (GRID_MAP, "ros2msg", "cdr")
    ours = layers_of(decode_with_aigtool(schema.data.decode(), message.data))
    for name, got in (("elevation", ours["elevation"]), ("credibility", ours["credibility"])):
        want = view.elevation_m if name == "elevation" else view.credibility
        np.testing.assert_array_equal(got, want)
    # the reference library (mcap_ros2) reads the same values
    np.testing.assert_array_equal(layers_of(ref)["elevation"], view.elevation_m)


def test_rosbag2_folder_reads_with_rosbags(gm_outputs: tuple[Path, Path, Path]) -> None:
    from rosbags.rosbag2 import Reader

    build, _, bag = gm_outputs
    view = read_build(build)
    assert (bag / "metadata.yaml").is_file()
    with Reader(bag) as reader:
        (conn,) = reader.connections
        assert conn.msgtype == GRID_MAP and conn.digest == gridmap_definition()[1]
        rows = [(t, raw) for _, t, raw in reader.messages()]
    assert len(rows) >= 2  # snapshots every 5 s of the 12-s walk, then the final map
    assert [t for t, _ in rows] == sorted(t for t, _ in rows)
    final = layers_of(decode_with_aigtool(conn.msgdef.data, rows[-1][1]))
    np.testing.assert_array_equal(final["elevation"], view.elevation_m)
    np.testing.assert_array_equal(final["credibility"], view.credibility)


def test_an_existing_bag_folder_is_kept_without_force(gm_outputs: tuple[Path, Path, Path]
                                                      ) -> None:
    build, _, bag = gm_outputs
    before = sorted(p.name for p in bag.iterdir())
    code, _, err = run("export", str(build), "--format", "grid_map", "-o", str(bag))
    assert code == 1 and err.startswith("Error: ") and "--force" in err
    assert sorted(p.name for p in bag.iterdir()) == before
    assert not [p for p in bag.parent.iterdir() if p.name.startswith(".")]
