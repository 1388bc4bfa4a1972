"""The simulator end to end: the record stream, determinism, the CLI, the files, read-back."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aigtool.commands.simulate import command
from aigtool.config import LEG_NAMES, Config
from aigtool.errors import AigtoolError
from aigtool.ingest.records import FootForce, Imu, JointState, Range, Transform, sort_key
from aigtool.ingest.serial import HEAD_JOINT_NAMES, JOINT_NAMES, decode_bytes
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import Simulation, settings_from_config, simulate

CFG = Config()
_RUNS: dict[tuple[object, ...], Simulation] = {}


def run(terrain: str = "flat", duration: float = 8.0, **kw: object) -> Simulation:
    key = (terrain, duration, tuple(sorted(kw.items())))
    if key not in _RUNS:
        _RUNS[key] = simulate(settings_from_config(CFG, terrain, duration_s=duration, **kw),
                              CFG)
    return _RUNS[key]


def test_rates_and_counts() -> None:
    sim = run()
    recs = sim.log_records
    joints = [r for r in recs if isinstance(r, JointState) and r.names == JOINT_NAMES]
    assert len(joints) == 400
    heads = [r for r in recs if isinstance(r, JointState) and r.names != JOINT_NAMES]
    assert len(heads) == 880 and all(r.names == HEAD_JOINT_NAMES for r in heads)
    assert len([r for r in recs if isinstance(r, Imu)]) == 400
    assert len([r for r in recs if isinstance(r, FootForce)]) == 6 * 400
    assert len([r for r in recs if isinstance(r, Range) and r.sensor == "laser"]) == 800
    assert len([r for r in recs if isinstance(r, Range) and r.sensor == "ir"]) == 80
    statics = [r for r in recs if isinstance(r, Transform)]
    assert {(t.parent, t.child) for t in statics} == {("base_link", "imu_link"),
                                                       ("base_link", "head_base")}
    assert all(t.static for t in statics)
    dt = np.diff([r.t_ns for r in joints])
    assert np.all(dt == 20_000_000)


def test_records_are_in_pipeline_order() -> None:
    recs = run().log_records
    keys = [sort_key(r, i) for i, r in enumerate(recs)]
    assert keys == sorted(keys)


def test_all_formats_carry_the_serial_values() -> None:
    sim = run()
    decoded, stats = decode_bytes(sim.serial_bytes, "sim")
    assert stats.bytes_skipped == 0 and stats.crc_failures == 0
    assert len(decoded) == len(sim.decoded_records)
    log = [r for r in sim.log_records if not isinstance(r, Transform)]
    assert len(decoded) == len(log)
    for a, b in zip(decoded, log, strict=True):
        assert type(a) is type(b) and a.t_ns == b.t_ns
    # Each range reading follows the head angles it was taken at.
    for i, r in enumerate(decoded):
        if isinstance(r, Range):
            head = decoded[i - 1]
            assert isinstance(head, JointState) and head.names == HEAD_JOINT_NAMES
            assert head.t_ns == r.t_ns and head.source == r.sensor


def test_same_arguments_same_bytes_other_seed_other_noise() -> None:
    a = run()
    b = simulate(settings_from_config(CFG, "flat", duration_s=8.0), CFG)
    assert a.serial_bytes == b.serial_bytes
    np.testing.assert_array_equal(a.survey_xyz_m, b.survey_xyz_m)
    c = run(seed=1)
    assert c.serial_bytes != a.serial_bytes
    # The terrain and the walk do not depend on the seed, only the noise does.
    np.testing.assert_array_equal(c.truth.body_xyz_m, a.truth.body_xyz_m)


def test_with_pose_adds_ground_truth_tf() -> None:
    sim = run(with_pose=True)
    tf = [r for r in sim.log_records if isinstance(r, Transform) and not r.static]
    assert len(tf) == 400
    assert all((t.parent, t.child) == ("odom", "base_link") for t in tf)
    np.testing.assert_allclose(np.array([t.translation_m for t in tf]), sim.truth.body_xyz_m)
    assert all(t.source == CFG.topics.tf for t in tf)
    assert not [r for r in run().log_records if isinstance(r, Transform) and not r.static]


def test_outliers_and_odometric_error_options() -> None:
    clean = run("flat", 20.0)
    dirty = run("flat", 20.0, outlier_fraction=0.3)

    def laser(sim: Simulation) -> np.ndarray:
        return np.array([r.range_m for r in sim.log_records
                         if isinstance(r, Range) and r.sensor == "laser"])

    bad = np.abs(laser(dirty) - laser(clean)) > 0.1
    assert bad.mean() == pytest.approx(0.3 * (1 - 0.1 / 4.8 * 2), abs=0.05)
    slippery = run("flat", 20.0, odometry_error_pct=10.0)
    assert slippery.truth.walked_m < clean.truth.walked_m


def test_settings_are_checked() -> None:
    with pytest.raises(AigtoolError,
                       match=r"--walk-speed = 0.5 is invalid: expected m/s in \(0, 0.3\]"):
        settings_from_config(CFG, "flat", speed_mps=0.5)
    with pytest.raises(AigtoolError, match="unknown terrain 'moon'"):
        settings_from_config(CFG, "moon")
    with pytest.raises(AigtoolError, match="--duration"):
        settings_from_config(CFG, "flat", duration_s=-1.0)
    s = settings_from_config(CFG, "outdoor")
    assert s.duration_s == 60.0 and s.gait == "tripod" and s.odometry_error_pct == 3.0


def invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(command, list(args))
    return result.exit_code, result.output


def test_cli_writes_every_output(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code, text = invoke("--terrain", "flat", "--duration", "6", "--format", "serial,mcap",
                        "-o", str(out))
    assert code == 0, text
    names = sorted(p.name for p in out.iterdir())
    assert names == ["flat.mcap", "flat.serial", "sim.json", "survey.csv", "survey.ply",
                     "truth.csv"]
    meta = json.loads((out / "sim.json").read_text())
    assert meta["settings"]["seed"] == 0 and meta["settings"]["terrain"] == "flat"
    assert meta["version"] and meta["formats"] == ["serial", "mcap"]
    assert set(meta["files"]) == set(names) - {"sim.json"}
    truth = (out / "truth.csv").read_text().splitlines()
    assert truth[0] == "kind,t_ns,leg,x,y,z,roll,pitch,yaw"
    kinds = {line.split(",")[0] for line in truth[1:]}
    assert kinds == {"body", "touchdown"}
    assert not list(tmp_path.glob(".run*"))  # no temporary directory left behind


def test_cli_refuses_a_non_empty_directory_without_force(tmp_path: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    args = ("--terrain", "flat", "--duration", "3", "--format", "serial", "-o", str(out))
    assert invoke(*args)[0] == 0  # empty: fine
    (out / "mine.txt").write_text("keep")
    result = CliRunner().invoke(command, list(args))
    assert result.exit_code != 0
    assert isinstance(result.exception, AigtoolError)
    assert str(result.exception) == f"{out} exists; use --force to overwrite"
    assert (out / "mine.txt").read_text() == "keep"
    assert invoke(*args, "--force")[0] == 0
    assert not (out / "mine.txt").exists()


def test_cli_rejects_bad_options(tmp_path: Path) -> None:
    code, text = invoke("--terrain", "flat", "--format", "mcap,tiff", "-o", str(tmp_path / "x"))
    assert code == 2 and "unknown format tiff" in text
    code, text = invoke("--terrain", "lava", "-o", str(tmp_path / "x"))
    assert code == 2 and "lava" in text
    code, text = invoke("--terrain", "flat", "--outliers", "1.5", "-o", str(tmp_path / "x"))
    assert code == 2


def test_survey_files_agree_and_open3d_reads_the_ply(tmp_path: Path) -> None:
    # the grid survey: heights with noise in z (the station survey: tests/sim/test_survey.py)
    sim = run("parcours", 4.0, survey_spacing_m=0.05, survey_method="grid")
    write_outputs(sim, tmp_path / "o", ["serial"], cfg=CFG)
    csv = np.loadtxt(tmp_path / "o" / "survey.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(csv, sim.survey_xyz_m, atol=1e-9)
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(tmp_path / "o" / "survey.ply"))
    np.testing.assert_allclose(np.asarray(pc.points), csv, atol=1e-6)
    # The survey measures the terrain: heights within a few sigma of the truth.
    true_z = sim.terrain.height(csv[:, 0], csv[:, 1])
    assert np.abs(csv[:, 2] - true_z).max() < 6 * 0.002
    assert np.std(csv[:, 2] - true_z) == pytest.approx(0.002, rel=0.1)


# ---------------------------------------------------------------- read back with the references


def expected_by_topic(sim: Simulation) -> dict[str, list[object]]:
    t = CFG.topics
    out: dict[str, list[object]] = {}
    for r in sim.log_records:
        if isinstance(r, JointState):
            topic = t.joint_states
        elif isinstance(r, FootForce):
            topic = t.foot_wrench.format(leg=r.leg)
        elif isinstance(r, Range):
            topic = t.laser if r.sensor == "laser" else t.ir
        elif isinstance(r, Imu):
            topic = t.imu
        else:
            assert isinstance(r, Transform)
            topic = t.tf_static if r.static else t.tf
        out.setdefault(topic, []).append(r)
    return out


def stamp_ns(header: object) -> int:
    s = header.stamp  # type: ignore[attr-defined]
    sec = s.sec if hasattr(s, "sec") else s.secs
    nsec = s.nanosec if hasattr(s, "nanosec") else s.nsecs
    return int(sec) * 1_000_000_000 + int(nsec)


def compare(topic: str, msg: object, rec: object, log_ns: int) -> None:
    m = msg
    if isinstance(rec, Transform):
        tfs = m.transforms  # type: ignore[attr-defined]
        assert rec.child in [tf.child_frame_id for tf in tfs]
        tf = next(tf for tf in tfs if tf.child_frame_id == rec.child)
        assert tf.header.frame_id == rec.parent and stamp_ns(tf.header) == rec.t_ns
        tr, q = tf.transform.translation, tf.transform.rotation
        assert [tr.x, tr.y, tr.z] == rec.translation_m.tolist()
        assert [q.x, q.y, q.z, q.w] == rec.rotation_xyzw.tolist()
        return
    assert stamp_ns(m.header) == rec.t_ns == log_ns  # type: ignore[attr-defined]
    if isinstance(rec, JointState):
        assert tuple(m.name) == rec.names  # type: ignore[attr-defined]
        assert list(m.position) == rec.position_rad.tolist()  # type: ignore[attr-defined]
    elif isinstance(rec, FootForce):
        f = m.wrench.force  # type: ignore[attr-defined]
        assert m.header.frame_id == f"{rec.leg}_foot"  # type: ignore[attr-defined]
        assert [f.x, f.y, f.z] == rec.force_n.tolist()
    elif isinstance(rec, Range):
        assert m.header.frame_id == rec.frame_id  # type: ignore[attr-defined]
        got = float(m.range)  # type: ignore[attr-defined]
        assert got == rec.range_m or (math.isinf(got) and math.isinf(rec.range_m))
        assert float(m.min_range) == rec.min_range_m  # type: ignore[attr-defined]
        assert float(m.max_range) == rec.max_range_m  # type: ignore[attr-defined]
    elif isinstance(rec, Imu):
        w, a = m.angular_velocity, m.linear_acceleration  # type: ignore[attr-defined]
        assert [w.x, w.y, w.z] == rec.angular_velocity_rps.tolist()
        assert [a.x, a.y, a.z] == rec.linear_acceleration_mps2.tolist()
        assert m.orientation_covariance[0] == -1.0  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> tuple[Simulation, Path]:
    sim = run("outdoor", 6.0, with_pose=True, outlier_fraction=0.3)
    out = tmp_path_factory.mktemp("formats") / "run"
    write_outputs(sim, out, ["mcap", "ros2", "ros1", "serial"], cfg=CFG)
    return sim, out


def check_stream(sim: Simulation, got: list[tuple[str, object, int]]) -> None:
    expected = expected_by_topic(sim)
    by_topic: dict[str, list[tuple[object, int]]] = {}
    for topic, msg, log_ns in got:
        by_topic.setdefault(topic, []).append((msg, log_ns))
    assert set(by_topic) == set(expected)
    for topic, recs in expected.items():
        msgs = by_topic[topic]
        if topic == CFG.topics.tf_static:
            assert len(msgs) >= 1
            for rec in recs:
                compare(topic, msgs[0][0], rec, msgs[0][1])
            continue
        assert len(msgs) == len(recs), topic
        for (msg, log_ns), rec in zip(msgs, recs, strict=True):
            compare(topic, msg, rec, log_ns)


def test_mcap_reads_back_with_the_mcap_library(written: tuple[Simulation, Path]) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    sim, out = written
    got = []
    with open(out / "outdoor.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=True):
            got.append((channel.topic, msg, message.log_time))
    check_stream(sim, got)


@pytest.mark.parametrize("fmt", ["outdoor_ros2", "outdoor.bag"])
def test_bags_read_back_with_rosbags(written: tuple[Simulation, Path], fmt: str) -> None:
    from rosbags.highlevel import AnyReader

    sim, out = written
    got = []
    with AnyReader([out / fmt]) as reader:
        for conn, t, raw in reader.messages():
            got.append((conn.topic, reader.deserialize(raw, conn.msgtype), t))
    check_stream(sim, got)


def test_serial_capture_is_the_codec_stream(written: tuple[Simulation, Path]) -> None:
    sim, out = written
    data = (out / "outdoor.serial").read_bytes()
    assert data == sim.serial_bytes
    records, stats = decode_bytes(data, "outdoor.serial")
    assert stats.frames_decoded > 0 and stats.bytes_skipped == 0
    for a, b in zip(records, sim.decoded_records, strict=True):
        assert type(a) is type(b) and a.t_ns == b.t_ns


def test_every_leg_has_its_wrench_topic(written: tuple[Simulation, Path]) -> None:
    sim, _ = written
    topics = set(expected_by_topic(sim))
    for leg in LEG_NAMES:
        assert f"/foot/{leg}/wrench" in topics
