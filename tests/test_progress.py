"""Progress of the long commands (issue 16 item 5): aigtool/commands/progress.py.

On a terminal a bar on stderr; elsewhere one line per stage; `--quiet` neither; `-v` the time of
each stage and the total. The commands run in-process (click's CliRunner, whose stderr is no
terminal); the bar is tested on a stream that says it is one. Timing lines are checked for
their presence and shape, never their values.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

from aigtool.cli import cli
from aigtool.commands.progress import Progress

TIMING = re.compile(r"^(\w+): (.+): \d+\.\d\d s$")
TOTAL = re.compile(r"^(\w+): total \d+\.\d\d s$")


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def run(*args: str) -> tuple[str, str]:
    r = CliRunner().invoke(cli, list(args))
    assert r.exit_code == 0, r.output
    return r.stdout, r.stderr


def stage_lines(err: str, command: str) -> list[str]:
    return [line for line in err.splitlines()
            if line.startswith(f"{command}: ") and not TIMING.match(line)
            and not TOTAL.match(line)]


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("p") / "sim"
    run("simulate", "--terrain", "parcours", "--duration", "4", "--format", "mcap", "-q",
        "-o", str(out))
    return out


@pytest.fixture(scope="module")
def built(sim: Path) -> tuple[Path, str, str]:
    """A build, and the stdout and stderr of its `build -v`."""
    out = sim.parent / "build"
    stdout, stderr = run("build", str(sim / "parcours.mcap"), "-o", str(out), "-v")
    return out, stdout, stderr


# ---------------------------------------------------------------- the helper itself

def test_one_line_per_stage_where_stderr_is_no_terminal() -> None:
    err = io.StringIO()
    with Progress("build", stream=err) as shown:
        shown.stage("reading the log")
        shown.update(5, 10)
        shown.stage("mapping")
        shown.update(10, 10)
    assert err.getvalue() == "build: reading the log\nbuild: mapping\n"


def test_a_bar_on_a_terminal_cleared_at_the_end_of_its_stage() -> None:
    err = _Terminal()
    with Progress("build", stream=err) as shown:
        shown.stage("mapping")
        shown.update(3, 10)
        shown.update(10, 10)
    text = err.getvalue()
    assert "\rbuild: mapping" in text.replace("\x1b[K", "")
    assert "[" + "#" * 30 + "] 100%" in text
    assert "\n" not in text, "a transient bar: nothing is left on the terminal"
    assert text.endswith("\r\x1b[K")


def test_quiet_shows_nothing_even_on_a_terminal() -> None:
    for stream in (io.StringIO(), _Terminal()):
        with Progress("build", quiet=True, verbose=True, stream=stream) as shown:
            shown.stage("mapping")
            shown.update(1, 2)
            shown.say("hello")
        assert stream.getvalue() == ""


def test_verbose_gives_each_stage_its_time_and_the_total() -> None:
    err = io.StringIO()
    with Progress("export", verbose=True, stream=err) as shown:
        shown.stage("reading the build")
        shown.stage("writing x.mcap")
    lines = err.getvalue().splitlines()
    assert [TIMING.match(x).group(2) for x in lines if TIMING.match(x)] == [
        "reading the build", "writing x.mcap"]
    assert TOTAL.match(lines[-1])


def test_an_error_leaves_no_half_drawn_bar_and_no_total() -> None:
    err = _Terminal()
    with pytest.raises(RuntimeError), Progress("build", verbose=True, stream=err) as shown:
        shown.stage("mapping")
        shown.update(1, 4)
        raise RuntimeError("boom")
    assert err.getvalue().endswith("\r\x1b[K")
    assert "total" not in err.getvalue()


# ---------------------------------------------------------------- the commands

def test_build_shows_its_stages_and_with_v_their_times(built: tuple[Path, str, str]) -> None:
    _, stdout, stderr = built
    assert stage_lines(stderr, "build")[-3:] == [
        "build: reading the log", "build: mapping", "build: writing the outputs"]
    timed = [TIMING.match(x).group(2) for x in stderr.splitlines() if TIMING.match(x)]
    assert timed == ["reading the log", "mapping", "writing the outputs"]
    assert TOTAL.match(stderr.splitlines()[-1])
    assert "build:" not in stdout, "stdout keeps the summary table alone"


def test_build_quiet_prints_nothing(sim: Path, tmp_path: Path) -> None:
    stdout, stderr = run("build", str(sim / "parcours.mcap"), "-o", str(tmp_path / "b"), "-q")
    assert stdout == "" and stderr == ""


def test_export_report_and_simulate_show_their_stages(built: tuple[Path, str, str],
                                                      tmp_path: Path) -> None:
    bdir, _, _ = built
    _, err = run("export", str(bdir), "--format", "grid_map", "--every", "0",
                 "-o", str(tmp_path / "g.mcap"), "-v")
    assert stage_lines(err, "export") == ["export: reading the build", "export: writing g.mcap"]
    assert TOTAL.match(err.splitlines()[-1])
    _, err = run("report", str(bdir), "-o", str(tmp_path / "r.html"))
    assert stage_lines(err, "report") == ["report: reading the build", "report: writing r.html"]
    _, err = run("simulate", "--terrain", "parcours", "--duration", "1", "--format", "mcap",
                 "-o", str(tmp_path / "s"))
    assert stage_lines(err, "simulate") == ["simulate: simulating the walk",
                                            "simulate: writing the logs"]


def test_the_quiet_commands_print_nothing_on_stderr(built: tuple[Path, str, str],
                                                    tmp_path: Path) -> None:
    bdir, _, _ = built
    for args in (["export", str(bdir), "--format", "grid_map", "--every", "0",
                  "-o", str(tmp_path / "g.mcap")],
                 ["report", str(bdir), "-o", str(tmp_path / "r.html")],
                 ["simulate", "--terrain", "parcours", "--duration", "1", "--format", "mcap",
                  "-o", str(tmp_path / "s")]):
        _, err = run(*args, "-q")
        assert err == "", args


def test_compare_shows_a_stage_per_model(sim: Path, tmp_path: Path) -> None:
    stdout, err = run("compare", str(sim / "parcours.mcap"), "--survey",
                      str(sim / "survey.ply"), "--models", "aig,constant", "--passes", "1",
                      "-o", str(tmp_path / "c"), "-v")
    lines = stage_lines(err, "compare")
    assert "compare: mapping with aig" in lines and "compare: mapping with constant" in lines
    assert lines[-1] == "compare: writing the outputs"
    assert TOTAL.match(err.splitlines()[-1])
    assert "aig" in stdout  # the table stays on stdout
