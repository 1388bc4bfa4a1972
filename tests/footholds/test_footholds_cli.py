"""`aigtool footholds` as a user runs it: formats, --leg, --plot, errors, overrides."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from aigtool.cli import main
from aigtool.report.decisions import COLUMNS, read_decisions_csv


def run(*args: str) -> tuple[int, str, str]:
    err, out = io.StringIO(), io.StringIO()
    code = 0
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            main(["footholds", *args])
        except SystemExit as exc:
            code = int(exc.code or 0)
    return code, out.getvalue(), err.getvalue()


def test_table_csv_json(parcours_build: tuple[Path, Path]) -> None:
    build = str(parcours_build[0])
    rows = read_decisions_csv(parcours_build[0] / "decisions.csv")
    code, out, err = run("--build", build)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["index", "t_s", "leg"] and len(lines) == len(rows) + 1
    code, out, _ = run("--build", build, "--format", "csv")
    assert out == (parcours_build[0] / "decisions.csv").read_text()
    code, out, _ = run("--build", build, "--format", "json", "--leg", "LF,RM")
    obj = json.loads(out)
    assert {d["leg"] for d in obj["decisions"]} == {"LF", "RM"}
    assert len(obj["decisions"]) == sum(1 for r in rows if r["leg"] in ("LF", "RM"))
    assert set(obj["decisions"][0]) == set(COLUMNS) and obj["replayed"] is False


def test_output_file_and_force(parcours_build: tuple[Path, Path], tmp_path: Path) -> None:
    target = tmp_path / "d.csv"
    assert run("--build", str(parcours_build[0]), "--format", "csv", "-o", str(target))[0] == 0
    code, _, err = run("--build", str(parcours_build[0]), "--format", "csv", "-o", str(target))
    assert code == 1 and err.strip() == f"Error: {target} exists; use --force to overwrite"


def test_plot_writes_a_png(parcours_build: tuple[Path, Path], tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    target = tmp_path / "d5.png"
    code, out, err = run("--build", str(parcours_build[0]), "--plot", "5", "-o", str(target))
    assert code == 0, err
    assert out.strip() == f"wrote {target}"
    img = mpimg.imread(target)
    assert img.shape[0] > 300 and img.shape[1] > 600
    assert np.ptp(img[..., :3]) > 0.5  # not blank
    code, _, err = run("--build", str(parcours_build[0]), "--plot", "99999", "-o",
                       str(tmp_path / "x.png"))
    assert code == 1 and "no decision 99999" in err and not (tmp_path / "x.png").exists()


def test_bad_leg_and_bad_build(parcours_build: tuple[Path, Path], tmp_path: Path) -> None:
    code, out, err = run("--build", str(parcours_build[0]), "--leg", "LF,XX")
    assert code == 1 and out == ""
    assert err == ("Error: --leg: unknown leg XX; expected all or a comma list of "
                   "LF, LM, LR, RF, RM, RR\n")
    code, _, err = run("--build", str(tmp_path / "nope"))
    assert code == 1 and err == f"Error: {tmp_path / 'nope'}: no such build directory\n"
    code, _, err = run("--build", str(tmp_path))
    assert code == 1 and err == f"Error: {tmp_path}: not a build directory (no summary.json)\n"
    bad = tmp_path / "b"
    bad.mkdir()
    (bad / "summary.json").write_text("{}")
    (bad / "decisions.csv").write_text("index,t_ns\n1,2\n")
    code, _, err = run("--build", str(bad))
    assert code == 1 and err.startswith(f"Error: {bad / 'decisions.csv'}: line 1: expected header")
    code, _, err = run("--build", str(parcours_build[0]), "--step", "0.1")
    assert code == 1 and err == "Error: --step: expected DX,DY in metres, got '0.1'\n"


def test_overrides_recompute(parcours_build: tuple[Path, Path]) -> None:
    build = str(parcours_build[0])
    base = read_decisions_csv(parcours_build[0] / "decisions.csv")
    code, out, err = run("--build", build, "--format", "json", "--cred-min", "0", "--size",
                         "0.15", "-q")
    assert code == 0, err
    obj = json.loads(out)
    got = obj["decisions"]
    assert obj["replayed"] is True and len(got) == len(base)
    assert all(d["n_cells"] == 9 for d in got)  # 15 cm of 5 cm cells
    # cred_min 0: a scan only where cred(L) is exactly 0
    assert all(d["scan_request"] == (d["cred_L"] == 0.0) for d in got)
    assert [d["t_ns"] for d in got] == [r["t_ns"] for r in base]
    # the same parameters as the build reproduce its decisions exactly
    code, out, _ = run("--build", build, "--format", "csv", "--k-l", "edge", "-q")
    assert out == (parcours_build[0] / "decisions.csv").read_text()
    # a fixed step of 12 cm forward moves every nominal position off the foot by 12 cm
    code, out, _ = run("--build", build, "--format", "json", "--step", "0.12,0", "-q")
    fixed = json.loads(out)["decisions"]
    assert len(fixed) == len(base)
    assert [d["nominal_z"] for d in fixed] == [round(r["nominal_z"], 6) for r in base]
    assert any(abs(d["nominal_x"] - r["nominal_x"]) > 1e-3 for d, r in zip(fixed, base,
                                                                          strict=True))


@pytest.mark.parametrize("arg", ["--help"])
def test_help(arg: str) -> None:
    code, out, _ = run(arg)
    assert code == 0 and "--plot" in out and "--step" in out


def test_plot_takes_the_builds_threshold_and_frame(parcours_build: tuple[Path, Path],
                                                   tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    import aigtool.report.decisions as decisions

    build = tmp_path / "b"
    shutil.copytree(parcours_build[0], build)
    from aigtool.report.files import load_map, save_map

    summary = json.loads((build / "summary.json").read_text())
    assert summary["world_frame"] == "odom"
    summary["world_frame"] = "site"
    (build / "summary.json").write_text(json.dumps(summary))
    layers, meta = load_map(build / "footholds.aig")  # foot maps made with another threshold
    meta["footmap"]["footholds"]["cred_min"] = 0.9
    save_map(build / "footholds.aig", layers, meta, force=True)
    seen: dict[str, object] = {}
    monkeypatch.setattr(decisions, "write_decision_png", lambda *a, **k: seen.update(k))
    code, _, err = run("--build", str(build), "--plot", "5", "-o", str(tmp_path / "p.png"))
    assert code == 0, err
    assert seen["cred_min"] == 0.9 and seen["frame"] == "site"
