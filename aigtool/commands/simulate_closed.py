"""`aigtool simulate --closed-loop`: the walk on the pipeline's decisions (docs/simulator.md)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click

if TYPE_CHECKING:
    from aigtool.config import Config
    from aigtool.sim.simulate import SimSettings


def run_closed(settings: SimSettings, cfg: Config, *, closed_loop: bool, serial: bool,
               policy: str, formats: Sequence[str], output: Path | None, force: bool,
               write_survey_csv: bool, quiet: bool, verbose: bool = False) -> None:
    """Run the closed loop of every policy in `policy` and write them into `output`."""
    from aigtool.sim.policies import parse_policies

    if not closed_loop:
        raise click.UsageError("--policy needs --closed-loop")
    if serial:
        raise click.UsageError("--closed-loop and --serial exclude each other (the closed loop "
                               "decides with aigtool's own pipeline; --serial waits for live)")
    try:
        policies = parse_policies(policy)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--policy'") from None
    if output is None:
        raise click.UsageError("Missing option '-o' / '--output'.")
    from aigtool.closedloop import run_closed_loop, write_closed_loop
    from aigtool.errors import OutputError
    from aigtool.rules import load_rules

    # Refuse an existing output before the work, not after it.
    if output.exists() and not force and (not output.is_dir() or any(output.iterdir())):
        raise OutputError(f"{output} exists; use --force to overwrite")
    from aigtool.commands.progress import Progress

    rules = load_rules(cfg.rules or None)
    with Progress("simulate", quiet=quiet, verbose=verbose) as shown:
        results = []
        for p in policies:
            shown.stage(f"the closed loop of {p.name}")
            results.append(run_closed_loop(settings, cfg, rules, p))
        shown.stage("writing the outputs")
        stats = write_closed_loop(results, output, formats, cfg=cfg, force=force,
                                  write_survey_csv=write_survey_csv)
    if not quiet:
        for name, st in stats.items():
            click.echo(f"{name}: {st['steps']} steps: {st['expected']} as expected, "
                       f"{st['collision']} collisions, {st['stumble']} stumbles, "
                       f"{st['early']} early; {st['steps_with_scan']} with a scan "
                       f"({st['scan_wait_s']:g} s waited)")
        click.echo(f"wrote {output}")
