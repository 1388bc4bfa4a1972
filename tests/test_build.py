"""`aigtool build` as a user runs it: outputs, determinism, formats, bad input, pose."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from aigtool.build import run_build
from aigtool.cli import cli
from aigtool.config import Config
from aigtool.ingest.detect import open_log
from aigtool.ingest.order import sorted_records
from aigtool.pipeline import Pipeline
from aigtool.report.files import load_map
from aigtool.rules import load_rules
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate

REPO = Path(__file__).resolve().parents[1]
SAMPLES = REPO / "sample_logs"
FORMAT_FILES = {"mcap": "parcours.mcap", "ros2": "parcours_ros2", "ros1": "parcours.bag",
                "serial": "parcours.serial"}
OUTPUTS = ("map.aig", "elevation.png", "credibility.png", "map.ply", "elevation.ply",
           "summary.json", "decisions.csv", "footholds.aig", "timing.json", "pyramid.aig",
           "path.csv")


@pytest.fixture(scope="module")
def short_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20-second parcours walk in all four formats (cheap to build many times)."""
    cfg = Config()
    out = tmp_path_factory.mktemp("sim") / "parcours"
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=20.0), cfg)
    write_outputs(sim, out, ("mcap", "ros2", "ros1", "serial"), cfg=cfg)
    return out


def invoke(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args))
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


def build_cli(log: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    import contextlib
    import io

    from aigtool.cli import main

    err, outs = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(outs):
        try:
            main(["build", str(log), "-o", str(out), "--quiet", *extra])
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, outs.getvalue(), err.getvalue()


def test_build_writes_every_output(short_logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "b"
    code, stdout, stderr = build_cli(short_logs / "parcours.mcap", out)
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["log"]["format"] == "mcap"
    assert summary["pose_source"] == "legs"
    assert summary["sensors"]["laser"]["used"] > 1000
    assert summary["sensors"]["foot"]["used"] > 1000
    assert summary["map"]["cells_classified"] > 100
    assert "timing" not in summary
    timing = json.loads((out / "timing.json").read_text())
    assert sorted(timing) == ["real_time_factor", "wall_time_s"]
    assert timing["real_time_factor"] > 0 and timing["wall_time_s"] > 0
    assert len(summary["provenance"]["input_sha256"]) == 64
    layers, meta = load_map(out / "map.aig")
    assert meta["provenance"] == summary["provenance"]
    assert layers["base/occ"].shape == (160, 160, 200)
    assert stdout == ""  # --quiet: nothing on success (build_cli passes it)


def _bytes_of(out: Path) -> dict[str, bytes]:
    # timing.json, the wall time, is the one file a run measures rather than computes
    return {p.name: p.read_bytes() for p in out.iterdir() if p.name != "timing.json"}


def test_building_twice_gives_identical_bytes(short_logs: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert build_cli(short_logs / "parcours.serial", a)[0] == 0
    assert build_cli(short_logs / "parcours.serial", b)[0] == 0
    assert sorted(_bytes_of(a)) == sorted(set(OUTPUTS) - {"timing.json"})
    assert _bytes_of(a) == _bytes_of(b)


def test_the_four_formats_give_identical_grids(short_logs: Path, tmp_path: Path) -> None:
    grids = {}
    for fmt, name in FORMAT_FILES.items():
        out = tmp_path / fmt
        code, _, err = build_cli(short_logs / name, out)
        assert code == 0, err
        layers, _ = load_map(out / "map.aig")
        grids[fmt] = layers
    ref = grids["serial"]
    for fmt, layers in grids.items():
        assert sorted(layers) == sorted(ref)
        for key in ref:
            assert np.array_equal(layers[key], ref[key], equal_nan=True), (fmt, key)


def test_chunking_does_not_change_the_map(short_logs: Path) -> None:
    cfg = Config()
    rules = load_rules(None)
    with open_log(short_logs / "parcours.serial", cfg=cfg) as reader:
        records, _ = sorted_records(list(reader.records()))
    records = records[:6000]
    whole = Pipeline(cfg, rules)
    whole.feed(records)
    pieces = Pipeline(cfg, rules)
    i = 0
    for size in (1, 2, 3, 17, 250, 1000):
        while i < len(records):
            pieces.feed(records[i:i + size])
            i += size
            if i > 400 * size:
                break
    pieces.feed(records[i:])
    assert whole.base_map is not None and pieces.base_map is not None
    la, _ = whole.base_map.to_layers()
    lb, _ = pieces.base_map.to_layers()
    for key in la:
        assert np.array_equal(la[key], lb[key], equal_nan=True), key
    ta, pa = whole.trajectory
    tb, pb = pieces.trajectory
    assert np.array_equal(ta, tb) and np.array_equal(pa, pb)
    assert whole.summary() == pieces.summary()


def test_existing_output_needs_force(short_logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "b"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    code, _, err = build_cli(short_logs / "parcours.serial", out)
    assert code == 1
    assert err == f"Error: {out} exists; use --force to overwrite\n"
    assert (out / "keep.txt").read_text() == "mine"
    code, _, err = build_cli(short_logs / "parcours.serial", out, "--force")
    assert code == 0, err
    assert not (out / "keep.txt").exists()


@pytest.mark.parametrize("what", ["missing", "empty", "text", "directory"])
def test_unreadable_inputs_are_one_line_errors(tmp_path: Path, what: str) -> None:
    log = tmp_path / "log.mcap"
    if what == "empty":
        log.write_bytes(b"")
    elif what == "text":
        log.write_text("hello, this is not a log\n")
    elif what == "directory":
        log.mkdir()
    out = tmp_path / "out"
    code, _, err = build_cli(log, out)
    assert code == 1
    assert err.startswith(f"Error: {log}") and err.count("\n") == 1, err
    assert not out.exists()


def test_a_log_without_usable_sensor_is_refused(tmp_path: Path) -> None:
    log = REPO / "tests" / "data"
    bags = sorted(log.glob("*.bag"))
    assert bags, "tests/data holds ROS 1 fixtures"
    out = tmp_path / "out"
    code, _, err = build_cli(bags[0], out)
    assert code == 1
    assert err.startswith(f"Error: {bags[0]}") and "no usable sensor" in err, err
    assert err.count("\n") == 1
    assert not out.exists()


def _corruptions(data: bytes, n: int) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(len(data))
    out: list[tuple[str, bytes]] = []
    for off in sorted(rng.integers(1, len(data), n // 2).tolist()):
        out.append((f"truncated at {off}", data[:off]))
    for off in sorted(rng.integers(0, len(data), n - n // 2).tolist()):
        flipped = bytearray(data)
        flipped[off] ^= 0xFF
        out.append((f"byte {off} flipped", bytes(flipped)))
    return out


def _check_bad_build(log: Path, out: Path, label: str) -> None:
    code, _, err = build_cli(log, out)
    if code == 0:
        # corruption a format cannot detect (a float inside an unchecked payload, a frame the
        # serial decoder resynchronised over): the build must then be complete
        assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUTS), label
        shutil.rmtree(out)
    else:
        assert code == 1, (label, err)
        assert err.startswith(f"Error: {log}"), (label, err)
        assert err.count("\n") == 1 and "Traceback" not in err, (label, err)
        assert not out.exists(), label
    leftovers = [p for p in out.parent.iterdir() if p.name.startswith(".")]
    assert not leftovers, (label, leftovers)


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "serial"])
def test_corrupted_logs_fail_cleanly_or_build_completely(short_logs: Path, tmp_path: Path,
                                                         fmt: str) -> None:
    src = short_logs / FORMAT_FILES[fmt]
    data = src.read_bytes()
    for label, bad in _corruptions(data, 10):
        log = tmp_path / src.name
        log.write_bytes(bad)
        _check_bad_build(log, tmp_path / "out", f"{fmt} {label}")


def test_corrupted_ros2_bags_fail_cleanly_or_build_completely(short_logs: Path,
                                                              tmp_path: Path) -> None:
    src = short_logs / FORMAT_FILES["ros2"]
    storage = sorted(src.glob("*.mcap"))[0]
    for label, bad in _corruptions(storage.read_bytes(), 6) + [
            ("metadata garbled", b""), ("metadata truncated", b"")]:
        bag = tmp_path / "bag"
        shutil.copytree(src, bag)
        if label.startswith("metadata"):
            meta = bag / "metadata.yaml"
            text = meta.read_bytes()
            meta.write_bytes(text[: len(text) // 3] if "truncated" in label
                             else text.replace(b":", b"", 5))
        else:
            (bag / storage.name).write_bytes(bad)
        _check_bad_build(bag, tmp_path / "out", f"ros2 {label}")
        shutil.rmtree(bag)


@pytest.mark.skipif(not SAMPLES.is_dir(), reason="sample_logs/ not present")
@pytest.mark.parametrize("name", ["parcours/parcours.mcap", "parcours/parcours.bag",
                                  "parcours/parcours.serial", "outdoor/outdoor.mcap"])
def test_truncated_sample_logs_fail_cleanly(tmp_path: Path, name: str) -> None:
    data = (SAMPLES / name).read_bytes()
    # early cuts keep the builds short; the readers' own tests cover every offset
    for off in (0, 1, 7, 64, 300, 4_096, 50_000, 200_000):
        log = tmp_path / Path(name).name
        log.write_bytes(data[:off])
        _check_bad_build(log, tmp_path / "out", f"{name} truncated at {off}")


def test_leg_odometry_stays_within_the_simulated_odometric_error(tmp_path: Path) -> None:
    cfg = Config()
    err_pct = 5.0
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=60.0,
                                        odometry_error_pct=err_pct), cfg)
    out = tmp_path / "sim"
    write_outputs(sim, out, ("serial",), cfg=cfg, write_survey_csv=False)
    outcome = run_build(out / "parcours.serial", tmp_path / "b", cfg, load_rules(None),
                        force=False)
    assert outcome.summary["pose_source"] == "legs"
    import pandas as pd

    truth = pd.read_csv(out / "truth.csv")
    body = truth[truth["kind"] == "body"]
    t_true = body["t_ns"].to_numpy()
    p_true = body[["x", "y", "z"]].to_numpy()
    # the estimate's world starts at the body: compare displacements from the start
    with open_log(out / "parcours.serial", cfg=cfg) as reader:
        records, _ = sorted_records(list(reader.records()))
    pipe = Pipeline(cfg, load_rules(None))
    pipe.feed(records)
    t_est, p_est = pipe.trajectory
    idx = np.searchsorted(t_est, t_true).clip(0, len(t_est) - 1)
    d_true = p_true - p_true[0]
    d_est = p_est[idx] - p_est[0]
    walked = np.linalg.norm(np.diff(p_true[:, :2], axis=0), axis=1).cumsum()
    walked = np.concatenate([[0.0], walked])
    err = np.linalg.norm(d_est[:, :2] - d_true[:, :2], axis=1)
    # odometry over-estimates by the slip; allow that plus 1 % of the distance and 2 cm
    bound = (err_pct / 100 + 0.01) * walked + 0.02
    assert np.all(err <= bound), float(np.max(err - bound))
    # and it does over-estimate: the slip is really in the log
    assert np.linalg.norm(d_est[-1, :2]) > np.linalg.norm(d_true[-1, :2])


# ---------------------------------------------------------------- build speed

def test_pictures_drawn_in_the_worker_or_here_are_the_same_bytes(
        short_logs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import aigtool.report.pictures as pics

    cfg = Config()
    rules = load_rules(None)
    run_build(short_logs / "parcours.serial", tmp_path / "worker", cfg, rules, force=False)
    monkeypatch.setattr(pics.multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    pictures = pics.MapPictures()
    assert pictures._pool is None  # no fork: drawn in this process
    run_build(short_logs / "parcours.serial", tmp_path / "here", cfg, rules, force=False)
    for name in ("elevation.png", "credibility.png"):
        assert (tmp_path / "worker" / name).read_bytes() == (tmp_path / "here" / name).read_bytes()


def test_picture_errors_come_back_from_the_worker() -> None:
    import aigtool.build as build

    pictures = build.MapPictures()
    try:
        pictures.draw([("x.png", "elevation", {"elevation_m": np.zeros((3, 3)),
                                               "cred": np.zeros((4, 4)), "origin_xy_m": (0, 0),
                                               "resolution_m": 0.1, "cred_min": 0.5})])
        with pytest.raises(ValueError):
            pictures.result()
    finally:
        pictures.close()


def test_parsing_the_rules_does_not_import_skfuzzy() -> None:
    import subprocess
    import sys

    code = ("import sys; from aigtool.rules import load_rules; load_rules(None); "
            "print('skfuzzy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=REPO)
    assert out.stdout.strip() == "False"


def test_membership_functions_sample_as_skfuzzy_does() -> None:
    import skfuzzy

    from aigtool.grid.fuzzy import membership

    def theirs(mf: str, p: tuple[float, ...], x: np.ndarray) -> np.ndarray:
        f = getattr(skfuzzy, mf)
        y = f(x, np.array(p)) if mf in ("trimf", "trapmf") else f(x, *p)
        return np.asarray(y, dtype=np.float64)

    for var in load_rules(None).variables.values():
        for term in var.terms.values():
            assert term.values.tobytes() == theirs(term.mf, term.params, var.universe).tobytes()
    rng = np.random.default_rng(7)
    for i in range(600):
        lo = float(rng.uniform(-5, 5))
        x = np.linspace(lo, lo + float(rng.uniform(0.1, 10)), int(rng.integers(2, 300)))
        mf = ("trimf", "trapmf", "gaussmf", "sigmf", "smf", "zmf")[i % 6]
        if mf in ("trimf", "trapmf"):
            p = np.sort(rng.choice(np.r_[x, rng.uniform(lo - 1, lo + 11, 5)],
                                   3 if mf == "trimf" else 4))
            if i % 4 == 0:
                p[1] = p[0]  # a vertical flank
            params = tuple(float(v) for v in p)
        else:
            a, b = sorted(rng.uniform(lo - 1, lo + 11, 2).tolist())
            params = (a, b if mf in ("smf", "zmf") else float(rng.uniform(0.01, 3)))
        assert membership(mf, params, x).tobytes() == theirs(mf, params, x).tobytes(), (
            mf, params)


def test_truncated_log_builds_what_precedes_the_cut_and_strict_refuses(short_logs: Path,
                                                                        tmp_path: Path) -> None:
    import json

    data = (short_logs / FORMAT_FILES["mcap"]).read_bytes()
    log = tmp_path / "cut.mcap"
    log.write_bytes(data[: len(data) * 3 // 4])
    code, _, err = build_cli(log, tmp_path / "strict", "--strict")
    assert code == 1 and "truncated" in err and "byte" in err, err
    assert not (tmp_path / "strict").exists()
    code, _, err = build_cli(log, tmp_path / "out")
    assert code == 0, err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    assert summary["log"]["bytes_skipped"] > 0
    assert summary["log"]["records"] > 0


def test_bag_folder_without_metadata_builds(short_logs: Path, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    shutil.copytree(short_logs / FORMAT_FILES["ros2"], bag)
    (bag / "metadata.yaml").unlink()
    code, _, err = build_cli(bag, tmp_path / "a")
    assert code == 0, err
    code, _, err = build_cli(bag, tmp_path / "b")
    assert code == 0, err
    assert ((tmp_path / "a" / "map.aig").read_bytes() == (tmp_path / "b" / "map.aig").read_bytes())
