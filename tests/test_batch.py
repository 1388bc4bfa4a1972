"""`aigtool batch` on a real LocalCluster of 2 worker processes (docs/batch.md).

The logs are simulated, 3 s each, so that a build takes a few seconds. One cluster serves the
module (the CLI reaches it with --scheduler); the 1-worker run starts its own, as a user's
plain `aigtool batch --workers 1` does.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import pandas as pd  # noqa: E402

from aigtool.batch import engine  # noqa: E402
from aigtool.batch.plan import PlanError, load_plan  # noqa: E402
from aigtool.cli import main  # noqa: E402

PLAN = """\
run = ["build", "metrics", "compare"]

[[logs]]
path = "{logs}"
survey = "{{dir}}/survey.ply"
truth = "{{dir}}/truth.csv"

[configs.grid]
"grid.cred_min" = {cred}
"""


def _cli(*args: str) -> int:
    try:
        main(list(args))
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


@pytest.fixture(scope="module")
def scenes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("scenes")
    assert _cli("simulate", "--terrain", "parcours", "--duration", "3", "--quiet",
                "-o", str(root / "good")) == 0
    (root / "broken").mkdir()
    (root / "broken" / "broken.mcap").write_bytes(b"not a log at all")
    for name in ("survey.ply", "truth.csv"):
        shutil.copy(root / "good" / name, root / "broken" / name)
    return root


def _plan(scenes: Path, name: str, logs: str, cred: str = "[0.3, 0.5]") -> Path:
    p = scenes / name
    p.write_text(PLAN.format(logs=logs, cred=cred))
    return p


@pytest.fixture(scope="module")
def cluster() -> Any:
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.worker.daemon": False}):
        c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                         dashboard_address=":0", silence_logs=50)
    yield c
    c.close()


@pytest.fixture(scope="module")
def two_workers(scenes: Path, cluster: Any, tmp_path_factory: pytest.TempPathFactory
                ) -> tuple[int, Path]:
    """The 4-job plan (two of them on a broken log) on 2 workers, 1 retry."""
    out = tmp_path_factory.mktemp("b2") / "out"
    plan = _plan(scenes, "four.toml", "*/*.mcap")
    rc = _cli("batch", str(plan), "-o", str(out), "--scheduler", cluster.scheduler_address,
              "--retries", "1")
    return rc, out


def _table(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "results.parquet")
    csv = pd.read_csv(out / "results.csv")
    assert list(csv.columns) == list(df.columns) and len(csv) == len(df)
    return df


def _attempts(out: Path, job: str) -> int:
    return len((out / "jobs" / f"{job}.attempts").read_text().splitlines())


def test_a_broken_log_is_retried_then_failed_and_recorded(two_workers: tuple[int, Path]
                                                          ) -> None:
    rc, out = two_workers
    assert rc == 1
    df = _table(out)
    assert len(df) == 4
    failed = df[df["status"] == "failed"]
    ok = df[df["status"] == "ok"]
    assert sorted(failed["log"]) == ["broken/broken.mcap"] * 2
    assert sorted(ok["log"]) == ["good/parcours.mcap"] * 2
    assert all("broken.mcap" in e and "IngestError" in e for e in failed["error"])
    for job in failed["job"]:
        assert _attempts(out, job) == 2  # the first try and one retry
        assert not (out / "builds" / job).exists()
    for _, row in ok.iterrows():
        assert _attempts(out, row["job"]) == 1
        assert (out / "builds" / row["job"] / "map.aig").is_file()
        assert row["metrics.elevation_mae_m"] >= 0
        assert row["run.job_s"] > 0
    # the two good jobs differ only by cred_min; the second is compared with the first
    assert sorted(ok["config.grid.cred_min"]) == [0.3, 0.5]
    assert ok["build.map.cells_defined"].nunique() == 1
    html = (out / "results.html").read_text()
    assert "broken/broken.mcap" in html and "<table" in html


def test_results_are_the_same_on_1_and_2_workers_and_resume_runs_nothing(
        two_workers: tuple[int, Path], scenes: Path, cluster: Any, tmp_path: Path) -> None:
    _, out2 = two_workers
    out1 = tmp_path / "out1"
    plan = _plan(scenes, "good.toml", "good/*.mcap")
    assert _cli("batch", str(plan), "-o", str(out1), "--workers", "1") == 0
    one = _table(out1)
    two = _table(out2)
    # columns that only the failed jobs fill (compare.error) are empty for the good ones
    two = two[two["status"] == "ok"].reset_index(drop=True).dropna(axis=1, how="all")
    one = one.dropna(axis=1, how="all")
    keep = [c for c in one.columns if not c.startswith("run.")]
    assert set(keep) == {c for c in two.columns if not c.startswith("run.")}
    pd.testing.assert_frame_equal(one[keep], two[keep])
    # the jobs' keys and so their seeds are the content hash, never the order
    assert list(one["job"]) == list(two["job"])
    first = (out1 / "results.csv").read_text()

    before = {j: _attempts(out1, j) for j in one["job"]}
    assert _cli("batch", str(plan), "-o", str(out1), "--resume",
                "--scheduler", cluster.scheduler_address) == 0
    again = _table(out1)
    assert {j: _attempts(out1, j) for j in one["job"]} == before
    assert again["run.resumed"].all()
    pd.testing.assert_frame_equal(again[keep], one[keep])
    assert first.splitlines()[0] == (out1 / "results.csv").read_text().splitlines()[0]


def test_resume_reruns_a_job_whose_outputs_do_not_verify(two_workers: tuple[int, Path],
                                                         scenes: Path) -> None:
    _, out = two_workers
    plan = load_plan(scenes / "four.toml")
    good = [j for j in plan.jobs if "good" in j.log.path]
    from aigtool.batch.jobs import verified_record

    assert all(verified_record(j, out) is not None for j in good)
    png = good[0].build_dir(out) / "elevation.png"
    data = png.read_bytes()
    png.write_bytes(data[:-1])
    try:
        assert verified_record(good[0], out) is None
        assert verified_record(good[1], out) is not None
    finally:
        png.write_bytes(data)


def test_a_worker_killed_mid_job_is_retried_by_the_scheduler(scenes: Path, cluster: Any,
                                                             tmp_path: Path) -> None:
    from distributed import Client

    plan = load_plan(_plan(scenes, "kill.toml", "good/*.mcap", cred="[0.4]"))
    (job,) = plan.jobs
    out = tmp_path / "out"
    out.mkdir()
    engine.write_inputs(plan, out)
    killed: list[int] = []

    def kill_when_started() -> None:
        attempts = out / "jobs" / f"{job.id}.attempts"
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not attempts.exists():
            time.sleep(0.05)
        time.sleep(0.5)  # inside the job now: loading the config and rules, or building
        pid = int(attempts.read_text().split()[2])
        os.kill(pid, signal.SIGKILL)
        killed.append(pid)

    watcher = threading.Thread(target=kill_when_started, daemon=True)
    watcher.start()
    with Client(cluster, set_as_default=False) as client:
        outcome = engine.run_batch(plan, out, client, retries=0, resume=False)
    watcher.join(timeout=10)
    assert killed, "the job never started"
    (row,) = outcome.rows
    assert row["status"] == "ok", row["error"]
    lines = (out / "jobs" / f"{job.id}.attempts").read_text().splitlines()
    assert len(lines) == 2 and int(lines[1].split()[2]) != killed[0]
    record = json.loads((out / "jobs" / f"{job.id}.json").read_text())
    assert record["key"] == job.key


# ---------------------------------------------------------------- bad input, before any job

def _error_line(capsys: pytest.CaptureFixture[str]) -> str:
    # Off a terminal, batch names each stage it starts ("batch: STAGE", docs/pipeline.md): the
    # error is the one line after them.
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert err and all(ln.startswith("batch: ") for ln in err[:-1]), err
    assert not err[-1].startswith("batch: "), err
    return err[-1]


def test_an_unknown_plan_key_is_one_line_and_exit_2(scenes: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    plan = tmp_path / "p.toml"
    plan.write_text(f'logs = ["{scenes}/good/parcours.mcap"]\nworkres = 3\n')
    assert _cli("batch", str(plan), "-o", str(tmp_path / "out")) == 2
    line = _error_line(capsys)
    assert "unknown key 'workres'" in line and str(plan) in line
    assert not (tmp_path / "out").exists()


def test_a_glob_matching_nothing_is_one_line_and_exit_2(scenes: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    plan = tmp_path / "p.toml"
    plan.write_text(f'[[logs]]\npath = "{scenes}/nowhere/*.mcap"\n')
    assert _cli("batch", str(plan), "-o", str(tmp_path / "out")) == 2
    line = _error_line(capsys)
    assert "logs[0].path" in line and "nowhere/*.mcap' matches nothing" in line
    assert not (tmp_path / "out").exists()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(scenes: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str],
                                                         monkeypatch: pytest.MonkeyPatch
                                                         ) -> None:
    import dask

    plan = _plan(scenes, "good.toml", "good/*.mcap")
    with dask.config.set({"distributed.comm.timeouts.connect": "2s"}):
        rc = _cli("batch", str(plan), "-o", str(tmp_path / "out"),
                  "--scheduler", "tcp://127.0.0.1:9")
    assert rc == 2
    line = _error_line(capsys)
    assert line.startswith("Error: scheduler tcp://127.0.0.1:9: cannot connect")
    assert not (tmp_path / "out").exists()


def test_bad_sweeps_name_their_key(scenes: Path, tmp_path: Path) -> None:
    plan = tmp_path / "p.toml"
    log = scenes / "good" / "parcours.mcap"
    cases = {
        '[rules.sweep]\n"neighbourhood.flat.1" = [0.2]\n': "neighbourhood.flat.1",
        '[rules.sweep]\n"neighbourhood.homogeneous.2" = [0.9]\n': "neighbourhood.homogeneous",
        '[configs.grid]\n"grid.nonsense" = [1]\n': "grid.nonsense",
        '[configs.grid]\n"grid.cred_min" = ["high"]\n': "grid.cred_min",
        'models = ["octomap"]\n': "octomap",
    }
    for body, key in cases.items():
        plan.write_text(f'logs = ["{log}"]\n' + body)
        with pytest.raises(PlanError, match=key.replace(".", r"\.")):
            load_plan(plan)


def test_workers_that_cannot_see_a_path_are_refused(scenes: Path, cluster: Any,
                                                    tmp_path: Path) -> None:
    from distributed import Client

    local = tmp_path / "only-here"
    shutil.copytree(scenes / "good", local)
    plan_path = tmp_path / "p.toml"
    plan_path.write_text(f'[[logs]]\npath = "{local}/parcours.mcap"\n')
    plan = load_plan(plan_path)
    (local / "parcours.mcap").unlink()  # gone for the workers
    out = tmp_path / "out"
    out.mkdir()
    with Client(cluster, set_as_default=False) as client, \
            pytest.raises(engine.BatchError, match="cannot see .*parcours.mcap.*shared file"):
        engine.check_workers(client, plan, out)


def test_without_the_extra_batch_says_how_to_install_it(
        scenes: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    plan = _plan(scenes, "good.toml", "good/*.mcap")
    assert _cli("batch", str(plan), "-o", str(tmp_path / "out")) == 2
    line = _error_line(capsys)
    assert "pip install 'aigtool[batch]'" in line


def test_the_plan_expands_every_combination_and_keys_jobs_by_content(scenes: Path,
                                                                     tmp_path: Path) -> None:
    log = scenes / "good" / "parcours.mcap"
    copy = tmp_path / "same-bytes.mcap"
    shutil.copy(log, copy)
    body = ('[configs.grid]\n"grid.cred_min" = {cred}\n'
            '[rules.sweep]\n"neighbourhood.homogeneous.3" = {homo}\n')
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(f'logs = ["{log}", "{log}"]\n' + body.format(cred="[0.3, 0.5]",
                                                             homo="[0.4, 0.6]"))
    b.write_text(f'logs = ["{copy}"]\n' + body.format(cred="[0.5, 0.3]", homo="[0.6, 0.4]"))
    pa, pb = load_plan(a), load_plan(b)
    assert len(pa.jobs) == 4 and len({j.key for j in pa.jobs}) == 4
    assert pa.param_keys == ["config.grid.cred_min", "rules.neighbourhood.homogeneous.3"]
    swept = {j.rules.params: j.rules.text for j in pa.jobs}
    assert "TERM homogeneous trapmf 0 0 0.3 0.4\n" in swept[(("neighbourhood.homogeneous.3",
                                                              0.4),)]
    # the same content in another order, under another file name: the same keys and seeds
    assert {j.key: j.seed for j in pa.jobs} == {j.key: j.seed for j in pb.jobs}
    assert [j.key for j in pa.jobs] != [j.key for j in pb.jobs]
