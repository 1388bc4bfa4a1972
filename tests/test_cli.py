"""The command line as a user meets it: help, version, config, error lines and exit codes."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from aigtool import __version__
from aigtool.cli import COMMANDS, cli, main
from aigtool.config import Config, dump_toml, load_config
from aigtool.errors import ConfigError


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(cli, list(args), catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def test_version() -> None:
    code, out, _ = run("--version")
    assert code == 0
    assert out.strip() == f"aigtool, version {__version__}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_help(name: str) -> None:
    code, out, _ = run(name, "--help")
    assert code == 0
    assert f"Usage: cli {name}" in out or f"Usage: aigtool {name}" in out
    # the first help line is a sentence, not empty
    body = out.split("\n\n", 2)[1].strip()
    assert len(body) > 20


def test_config_defaults_is_complete_commented_toml() -> None:
    code, out, _ = run("config", "--defaults")
    assert code == 0
    data = tomllib.loads(out)
    assert data["grid"]["resolution_xy_m"] == 0.05
    assert data["grid"]["resolution_z_m"] == 0.01
    assert data["sensors"]["laser"]["min_range_m"] == 0.2
    assert data["sensors"]["laser"]["max_range_m"] == 5.0
    assert data["robot"]["max_speed_mps"] == 0.3
    assert set(data["robot"]["legs"]) == {"LF", "LM", "LR", "RF", "RM", "RR"}
    assert out.count("\n# ") > 40  # every key carries a comment


def test_defaults_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text(dump_toml(Config()))
    assert load_config(p) == Config()
    assert load_config(p).sha256() == Config().sha256()


def test_partial_config_overrides_one_key(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text("[grid]\ncred_min = 0.4\n[robot.legs.LF]\nmount_x_m = 0.25\n")
    cfg = load_config(p)
    assert cfg.grid.cred_min == 0.4
    assert cfg.robot.legs["LF"].mount_x_m == 0.25
    assert cfg.robot.legs["RF"].mount_x_m == Config().robot.legs["RF"].mount_x_m
    assert cfg.sha256() != Config().sha256()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[grid]\nfoo = 1\n", r"unknown key 'grid\.foo'"),
        ("bogus = 1\n", r"unknown key 'bogus'"),
        ("[grid]\ncred_min = 1.5\n", r"key 'grid\.cred_min' = 1\.5 is out of range \[0\.0, 1\.0\]"),
        ("[grid]\ncred_min = 'high'\n", r"key 'grid\.cred_min' must be a number"),
        ("[grid]\nglobal_tile_cells = 12.5\n", r"'grid\.global_tile_cells' must be a whole number"),
        ("[pose]\nsource = 'gps'\n", r"'pose\.source' = 'gps' is not one of auto, tf"),
        ("[robot.legs.XX]\nmount_x_m = 0\n", r"unknown key 'robot\.legs\.XX'"),
        ("[sensors.laser]\nmin_range_m = 6.0\n",
         r"'sensors\.laser\.min_range_m' = 6\.0 must be below"),
        ("[grid\n", r"invalid TOML"),
    ],
)
def test_bad_config_is_a_config_error_naming_key_and_file(
    tmp_path: Path, text: str, message: str
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message) as info:
        load_config(p)
    assert str(info.value).startswith(str(p))


def test_bad_config_on_the_command_line_is_one_line_and_exit_1(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[grid]\nfoo = 1\n")
    with pytest.raises(SystemExit) as exc:
        main(["config", "--config", str(p)])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert err == f"Error: {p}: unknown key 'grid.foo'\n"


def test_missing_config_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "nope.toml")


def test_the_objects_left_at_exit_are_frozen_not_collected_one_by_one() -> None:
    # main() registers gc.freeze to run at exit (the last collection of a build's objects
    # costs 0.1-0.2 s of CPU); an in-process caller goes on collecting until then
    import subprocess
    import sys

    code = ("import atexit, gc\n"
            "atexit.register(lambda: print('frozen', gc.get_freeze_count() > 0))\n"
            "from aigtool.cli import main\n"
            "main(['config'])\n"
            "print('before exit', gc.get_freeze_count() > 0)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=Path(__file__).resolve().parents[1])
    assert out.stdout.splitlines()[-2:] == ["before exit False", "frozen True"]
