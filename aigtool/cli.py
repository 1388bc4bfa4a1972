"""The `aigtool` command line: a click group; the commands live in aigtool/commands/.

Only argument parsing, progress display and printing happen here; an AigtoolError becomes a
one-line `Error: ...` and exit code 1 (`aigtool diff` uses 2 for errors, as diff(1) does).
"""

from __future__ import annotations

import atexit
import gc
import importlib
import sys
from typing import Any

import click

from aigtool import __version__
from aigtool.errors import AigtoolError

# command name -> module in aigtool.commands; imported only when the command runs, so that
# `aigtool --help` and light commands do not pay for open3d, numba or the ROS libraries.
COMMANDS: dict[str, tuple[str, str]] = {
    "batch": ("batch", "Run many logs, configs, rules and models as jobs on Dask (extra batch)."),
    "build": ("build", "Rebuild the AIG from a log and export maps (PLY, PNG, .aig)."),
    "compare": ("compare", "Every cell model (AIG and baselines) on one log against a survey."),
    "config": ("config_cmd", "Print the default configuration or check a config file."),
    "diff": ("diff", "Compare two maps for CI: exit 0 equal, 1 different, 2 error."),
    "export": ("export", "Export a build's map for Foxglove (MCAP) or RViz (grid_map)."),
    "footholds": ("footholds", "Foothold decisions (Alg. 2) per step and leg: table, CSV, JSON."),
    "metrics": ("metrics", "Measure a build's map and footholds against a surveyed terrain."),
    "info": ("info", "Show what a log holds: topics, rates, sensors used, defects."),
    "report": ("report", "Write a build as one self-contained HTML page to share."),
    "live": ("live", "Map and decide footholds live from the robot's serial line."),
    "simulate": ("simulate", "Simulate LAURON on a known terrain: logs and the terrain's survey."),
}


class LazyGroup(click.Group):
    """A group whose commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name not in COMMANDS:
            return None
        module = importlib.import_module(f"aigtool.commands.{COMMANDS[cmd_name][0]}")
        cmd: click.Command = module.command
        return cmd

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="aigtool")
def cli() -> None:
    """aigtool: terrain maps and foothold decisions from walking-robot logs.

    Implements the advanced inference grid (AIG) of LAURON III: a 3D grid of occupancy and
    credibility updated with fuzzy gains from laser, IR and foot-force measurements.
    """


_FREEZE_AT_EXIT: list[bool] = []


def _freeze_at_exit() -> None:
    # The interpreter's last garbage collection at exit walks every object left: after a
    # build, numba's and the map's, 0.1-0.2 s of CPU at the very end of the command
    # (docs/performance.md, "The end of a build"). Moved out of its reach (gc.freeze) at exit
    # only, so that an in-process caller (the tests) goes on collecting until then.
    if not _FREEZE_AT_EXIT:
        _FREEZE_AT_EXIT.append(True)
        atexit.register(gc.freeze)


def main(argv: list[str] | None = None) -> Any:
    """Run the CLI; turn AigtoolError into `Error: ...` on stderr and a non-zero exit."""
    _freeze_at_exit()
    try:
        return cli.main(args=argv, prog_name="aigtool", standalone_mode=False)
    except click.exceptions.Abort:
        click.echo("Aborted.", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except AigtoolError as exc:
        click.echo(f"Error: {exc}", err=True)
        sys.exit(getattr(exc, "exit_code", 1))
    except BrokenPipeError:
        sys.exit(1)
