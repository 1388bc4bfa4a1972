"""`aigtool simulate`: a virtual LAURON III on a known terrain; logs plus the terrain's survey."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from aigtool.commands.options import (
    config_option,
    force_option,
    protects,
    quiet_option,
    verbose_option,
)
from aigtool.commands.progress import Progress
from aigtool.config import load_config
from aigtool.sim.names import FORMATS, TERRAIN_NAMES

if TYPE_CHECKING:
    from aigtool.config import Config
    from aigtool.sim.simulate import SimSettings


def _formats(ctx: click.Context, param: click.Parameter, value: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in value.split(",") if v.strip())
    if not names:
        raise click.BadParameter("give at least one format", ctx, param)
    unknown = [n for n in names if n not in FORMATS]
    if unknown:
        raise click.BadParameter(f"unknown format {', '.join(unknown)}; expected a comma list "
                                 f"of {', '.join(FORMATS)}", ctx, param)
    if len(set(names)) != len(names):
        raise click.BadParameter(f"a format repeats in {value!r}", ctx, param)
    return names


@click.command("simulate")
@protects('config_path')
@click.option("--terrain", required=True, type=click.Choice(TERRAIN_NAMES),
              help="parcours: the indoor course of the paper's Fig. 4/6 (steps up and down, "
              "a dead end); outdoor: uneven ground with stumps and bushes; flat; slope.")
@click.option("--duration", "duration_s", default=None, metavar="SECONDS",
              type=click.FloatRange(0, 86400, min_open=True),
              help="Log length [default: parcours 120, outdoor 60, flat 60, slope 60].")
@click.option("--seed", type=click.IntRange(0, 2**63 - 1), default=0, show_default=True,
              help="Seed of every noise source (the terrain is fixed).")
@click.option("--format", "formats", default="mcap", show_default=True, callback=_formats,
              metavar="LIST", help=f"Comma list of log formats: {', '.join(FORMATS)}.")
@click.option("--outliers", "outlier_fraction", type=click.FloatRange(0.0, 1.0), default=None,
              metavar="FRAC", help="Share of laser/IR readings that are wrong, uniform within "
              "range (daylight outdoors; paper IV) [default: config sim.outlier_fraction].")
@click.option("--odometry-error", "odometry_error_pct", type=click.FloatRange(0.0, 50.0,
              max_open=True), default=None, metavar="PCT", help="Legs slip: leg odometry "
              "over-estimates travel by this percentage [default: config, 3].")
@click.option("--gait", type=click.Choice(("tripod", "wave")), default=None,
              help="Leg coordination [default: config sim.gait, tripod].")
@click.option("--walk-speed", "speed_mps", type=float, default=None, metavar="M/S",
              help="Walking speed, at most robot.max_speed_mps (0.3) [default: 0.06].")
@click.option("--with-pose", is_flag=True, help="Add /tf odom->base_link from the ground truth "
              "at 50 Hz (off by default: the pose must come from leg odometry).")
@click.option("--survey-noise", "survey_noise_m", type=click.FloatRange(0.0, 1.0),
              default=None, metavar="M", help="Standard deviation of the survey heights "
              "[default: 0.002].")
@click.option("--survey-spacing", "survey_spacing_m", type=click.FloatRange(0.002, 1.0),
              default=None, metavar="M", help="Point spacing of the survey [default: 0.02].")
@click.option("--survey-method", "survey_method", type=click.Choice(("stations", "grid")),
              default="stations", show_default=True,
              help="stations: ray-cast from four survey stations (occlusion holes, noise along "
              "the rays); grid: the terrain's heights on a grid (the shipped samples).")
@click.option("--no-survey-csv", is_flag=True, help="Write survey.ply only, not survey.csv.")
@click.option("--serial", "serial", is_flag=True,
              help="Be a virtual robot: open a pseudo-terminal, print its device path, and "
              "stream the walk over it in real time as serial protocol v1 frames, answering "
              "the scan requests it receives (for `aigtool live`). Stops on Ctrl-C.")
@click.option("--speed", "time_factor", type=click.FloatRange(0.0, 1000.0, min_open=True),
              default=1.0, show_default=True, metavar="N",
              help="With --serial: stream N times faster than real time.")
@click.option("--link", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="With --serial: also make a symbolic link to the device here (a stable name, "
              "like /dev/serial/by-id/...), so that a restarted robot is found again.")
@click.option("--no-drop", "no_drop", is_flag=True,
              help="With --serial: wait for a full line instead of dropping frames, as a "
                   "flow-controlled line does (the walk then slows down with a slow reader).")
@click.option("--exit-at-end", is_flag=True,
              help="With --serial: exit when the walk is over instead of keeping the port open.")
@click.option("--timing", "timing_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="With --serial: write t_ns,type,mono_ns of every frame sent "
              "(CLOCK_MONOTONIC after the write), for latency benchmarks.")
@click.option("--closed-loop", "closed_loop", is_flag=True,
              help="Walk on the decisions: at every lift-off the pipeline decides the foothold, "
              "the leg swings there through the true terrain and outcomes.csv records what the "
              "foot met (docs/simulator.md, Closed loop).")
@click.option("--policy", "policy", default="aig", show_default=True, metavar="LIST",
              help="With --closed-loop: comma list of policies (aig, paper, feet, blind); "
              "several give one subdirectory each.")
@click.option("--ideal-robot", "ideal", is_flag=True,
              help="The ideal robot of the shipped samples: 1 N of foot-force noise, no "
              "kinematic calibration error, no sensor latency, no clustered outliers "
              "(docs/simulator.md, Realism).")
@click.option("-o", "--output", "output", default=None,
              type=click.Path(file_okay=False, path_type=Path),
              help="Output directory (created; refused if it exists and is not empty, unless "
              "--force). Required unless --serial; with --serial it receives the survey, "
              "truth.csv and sim.json of the run.")
@force_option
@quiet_option(also="summary lines")
@verbose_option
@config_option
def command(terrain: str, duration_s: float | None, seed: int, formats: tuple[str, ...],
            outlier_fraction: float | None, odometry_error_pct: float | None, gait: str | None,
            speed_mps: float | None, with_pose: bool, survey_noise_m: float | None,
            survey_spacing_m: float | None, survey_method: str, no_survey_csv: bool, serial: bool,
            time_factor: float, link: Path | None, no_drop: bool, exit_at_end: bool,
            timing_path: Path | None, closed_loop: bool, policy: str, ideal: bool,
            output: Path | None,
            force: bool, quiet: bool, verbose: bool,
            config_path: Path | None) -> None:
    """Simulate LAURON III walking a known terrain and write its logs, survey and truth.

    The robot walks the terrain's path with a tripod (or wave) gait while the head scans the
    ground about 40 cm ahead. DIR receives the log in each --format (<terrain>.mcap,
    <terrain>_ros2/, <terrain>.bag, <terrain>.serial), survey.ply and survey.csv (the terrain
    surface as a surveyor would measure it), truth.csv (body trajectory and every foot
    touch-down) and sim.json (the settings, seed and tool version). The same arguments give
    the same bytes.

    With --serial the robot walks live instead: see `aigtool live`.

    Examples:

    \b
      aigtool simulate --terrain parcours -o sim
      aigtool simulate --serial --terrain parcours --speed 2
    """
    from aigtool.sim.outputs import write_outputs
    from aigtool.sim.simulate import ideal_robot, settings_from_config, simulate

    cfg = load_config(config_path)
    if ideal:
        cfg = ideal_robot(cfg)
    settings = settings_from_config(
        cfg, terrain, duration_s=duration_s, seed=seed, gait=gait, speed_mps=speed_mps,
        odometry_error_pct=odometry_error_pct, outlier_fraction=outlier_fraction,
        with_pose=with_pose, survey_noise_m=survey_noise_m, survey_spacing_m=survey_spacing_m,
        survey_method=survey_method)
    if closed_loop or policy != "aig":
        from aigtool.commands.simulate_closed import run_closed

        run_closed(settings, cfg, closed_loop=closed_loop, serial=serial, policy=policy,
                   formats=formats, output=output, force=force,
                   write_survey_csv=not no_survey_csv, quiet=quiet, verbose=verbose)
        return
    if serial:
        _serve(settings, cfg, output, force, no_survey_csv, time_factor, link, exit_at_end,
               timing_path, quiet, lossless=no_drop)
        return
    for name, value in (("--link", link), ("--timing", timing_path)):
        if value is not None:
            raise click.UsageError(f"{name} needs --serial")
    if time_factor != 1.0:
        raise click.UsageError("--speed N (stream N times faster than real time) needs "
                               "--serial; the walking speed is --walk-speed M/S")
    if exit_at_end:
        raise click.UsageError("--exit-at-end needs --serial")
    if no_drop:
        raise click.UsageError("--no-drop needs --serial")
    if output is None:
        raise click.UsageError("Missing option '-o' / '--output' (required unless --serial).")
    with Progress("simulate", quiet=quiet, verbose=verbose) as shown:
        shown.stage("simulating the walk")
        sim = simulate(settings, cfg)
        shown.stage("writing the logs")
        meta = write_outputs(sim, output, formats, cfg=cfg, force=force,
                             write_survey_csv=not no_survey_csv)
    if not quiet:
        st = meta["stats"]
        click.echo(f"{output}: {', '.join(meta['files'])}")
        click.echo(f"walked {st['walked_m']:.2f} m in {settings.duration_s:g} s, "
                   f"{st['records']} records, {st['touchdowns']} foot touch-downs, "
                   f"{st['survey_points']} survey points")


def _serve(settings: SimSettings, cfg: Config, output: Path | None, force: bool,
           no_survey_csv: bool, time_factor: float, link: Path | None, exit_at_end: bool,
           timing_path: Path | None, quiet: bool, *, lossless: bool = False) -> None:
    import os
    import sys

    from aigtool.errors import AigtoolError
    from aigtool.sim.stream import VirtualRobot, open_pty, serve_pty

    def say(msg: str) -> None:
        if not quiet:
            click.echo(f"simulate: {msg}", err=True)

    robot = VirtualRobot(settings, cfg)
    if output is not None:
        from aigtool.sim.outputs import write_outputs
        from aigtool.sim.simulate import simulate

        write_outputs(simulate(settings, cfg), output, (), cfg=cfg, force=force,
                      write_survey_csv=not no_survey_csv)
        say(f"{output}: survey, truth.csv and sim.json of the run")
    master, path = open_pty(link)
    timing = None
    try:
        if timing_path is not None:
            try:
                timing = timing_path.open("w")
            except OSError as exc:
                raise AigtoolError(f"{timing_path}: cannot write: {exc.strerror}") from None
        # The device path on stdout, alone on its line, so that a script can read it.
        click.echo(path)
        sys.stdout.flush()
        say(f"virtual robot on {path}" + (f" (link {link})" if link else "")
            + f"; {robot.frames_total} frames over {settings.duration_s:g} s of walk"
            + (f" at {time_factor:g}x" if time_factor != 1.0 else "")
            + "; waiting for a reader (aigtool live --port " + str(link or path) + ")")
        st = serve_pty(robot, master, speed=time_factor, timing=timing, hold=not exit_at_end,
                       on_event=say, lossless=lossless)
        say(f"stopped: {st.frames_written} frames sent, {st.frames_dropped} dropped, "
            f"{st.requests} scan requests received")
    finally:
        os.close(master)
        if timing is not None:
            timing.close()
        if link is not None and link.is_symlink():
            link.unlink(missing_ok=True)
