"""`aigtool live --port DEV`: the build pipeline on the robot's serial line, as it walks."""

from __future__ import annotations

import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import click

from aigtool.commands.build import order_lines
from aigtool.commands.options import (
    config_option,
    force_option,
    protects,
    resolve_config,
    rules_option,
)


@click.command("live")
@protects('config_path', 'rules_path')
@click.option("--port", required=True, metavar="DEV",
              help="Serial device of the robot, e.g. /dev/ttyUSB0 (or the path `aigtool "
              "simulate --serial` prints).")
@click.option("--baud", type=click.IntRange(1200, 12_000_000), default=460_800,
              show_default=True, help="Line rate (protocol v1 needs about 115 kbit/s at "
              "LAURON's data rates; see docs/serial-protocol.md).")
@click.option("--record", "record", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write every byte received to this capture file (flushed "
              "every half second) [default: DIR/capture.serial]. `aigtool build` on it "
              "reproduces the session's final map.")
@click.option("-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=None, help="Output directory: snapshots during the session, the build's "
              "files at the end [default: aigtool-out/live-<UTC date and time>].")
@click.option("--snapshot-every", "snapshot_every_s", type=click.FloatRange(0.0, 86400.0),
              default=10.0, show_default=True, metavar="SECONDS",
              help="Write map.aig and the PNGs every SECONDS (0: only at the end).")
@click.option("--reconnect", "reconnect_s", type=click.FloatRange(0.0, 86400.0), default=10.0,
              show_default=True, metavar="SECONDS",
              help="When the port vanishes, try to reopen it for this long before giving up.")
@click.option("--timing", "timing_path", type=click.Path(dir_okay=False, path_type=Path),
              default=None, help="Write per-frame and per-decision latencies (CLOCK_MONOTONIC "
              "ns, CSV) for benchmarks.")
@config_option
@rules_option
@force_option
@click.option("--quiet", "-q", is_flag=True, help="No status line and no messages on stderr "
              "(errors still go there).")
def command(port: str, baud: int, record: Path | None, out_dir: Path | None,
            snapshot_every_s: float, reconnect_s: float, timing_path: Path | None,
            config_path: Path | None, rules_path: Path | None, force: bool,
            quiet: bool) -> None:
    """Map and decide footholds live from the robot's serial line.

    Decodes serial protocol v1 frames as they arrive and runs the same pipeline as `aigtool
    build`. At every lift-off it prints the foothold decision as one JSON line on stdout and,
    when cred(L) <= cred_min, sends a scan request to the robot. Everything received is
    recorded. Ctrl-C or SIGTERM stops: the final map, the PNGs, the PLYs, the decisions and
    summary.json are written into DIR (exit 0). A port that vanishes is retried for
    --reconnect seconds; after that the session ends the same way but exits 1.

    Examples:

    \b
      aigtool live --port /dev/ttyUSB0 -o out/session
      aigtool live --port /dev/ttyUSB0 --record run.serial --snapshot-every 5
    """
    t_start = time.perf_counter()
    from aigtool.errors import AigtoolError
    from aigtool.live import LiveOptions, run_live
    from aigtool.rules import load_rules

    cfg = resolve_config(config_path, rules_path)
    rules = load_rules(cfg.rules or None)
    if out_dir is None:
        stamp = datetime.now(UTC).strftime("%Y%m%d-%H%M%S")
        out_dir = Path("aigtool-out") / f"live-{stamp}"
    opts = LiveOptions(port=port, out_dir=out_dir, baud=baud, record=record,
                       snapshot_every_s=snapshot_every_s, reconnect_s=reconnect_s, force=force,
                       timing=timing_path)
    tty = sys.stderr.isatty() and not quiet
    state = {"status": False}

    def clear_status() -> None:
        if state["status"]:
            sys.stderr.write("\r\x1b[K")
            state["status"] = False

    def say(msg: str) -> None:
        if not quiet:
            clear_status()
            click.echo(f"live: {msg}", err=True)

    def status(line: str) -> None:
        sys.stderr.write("\r\x1b[K" + line[: 200])
        sys.stderr.flush()
        state["status"] = True

    def emit(line: str) -> None:
        # stdout and stderr may be the same terminal: the status line goes before a decision.
        clear_status()
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    # The session announces itself (through say) once the port and the outputs are checked.
    result = run_live(opts, cfg, rules, emit=emit, say=say, status=status if tty else None,
                      t_start=t_start)
    clear_status()
    live = result.summary["live"]
    if not quiet:
        lat = live["latency_ms"]
        dec = live["decision_latency_ms"]
        n_dec = result.summary["footholds"]["decisions"]
        click.echo(f"live: {live['frames_decoded']} frames, {live['bytes_skipped']} bytes "
                   f"skipped, {live['crc_errors']} CRC errors, {n_dec} decisions, "
                   f"{live['scan_requests_sent']} scan requests sent; map latency p50 "
                   f"{lat['p50']} ms, p99 {lat['p99']} ms; decision latency p99 {dec['p99']} ms",
                   err=True)
        for line in order_lines(result.summary["log"]):
            click.echo(f"live: {line}", err=True)
        click.echo(f"wrote {opts.out_dir} (capture {opts.capture_path})", err=True)
    if result.lost_port is not None:
        raise AigtoolError(f"{result.lost_port}; everything received until then is saved in "
                           f"{opts.out_dir}")
