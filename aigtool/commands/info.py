"""`aigtool info LOG`: what a log holds: sensors, topics, rates, duration, defects."""

from __future__ import annotations

import json
from pathlib import Path

import click

from aigtool.commands.options import config_option, resolve_config


@click.command("info")
@click.argument("log", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option("--strict", is_flag=True,
              help="Refuse a damaged log whole (cut, bad chunk CRC or compression, repeated "
                   "chunks) instead of reading it up to the damage and reporting what was lost "
                   "(docs/formats.md).")
@click.option("--no-predict", is_flag=True,
              help="Leave out what the build will do (the TF tree, the pose chain, the readings "
                   "used), which costs a dry run of the pipeline: only what the log holds, in "
                   "about half the time.")
@config_option
def command(log: Path, as_json: bool, config_path: Path | None, strict: bool,
            no_predict: bool) -> None:
    """Show what LOG holds: format, duration, topics with counts and rates, defects.

    LOG is an MCAP file, a ROS 2 bag (folder or .db3), a ROS 1 bag or a serial capture; the
    format is recognised from the content. The report lists which sensors aigtool uses for
    mapping (ranges, scans, clouds, foot forces, joints, IMU, TF, odometry), which topics it
    ignores and why, and what is wrong with the log: bytes skipped, CRC errors, header stamps
    going backwards, gaps over 1 s. Topic names come from the [topics] table of --config.

    Then what `aigtool build` will do with the log under --config: the TF tree with the rate
    of each edge, the pose source and its chain of frames, each sensor frame's chain to the
    world, and how many readings the build will use and why it drops the others (the build's
    own counts, from a dry run). When nothing would be mapped, it prints config lines that
    would map the log (docs/frames.md).

    Examples:

    \b
      aigtool info sample_logs/parcours/parcours.mcap
      aigtool info sample_logs/parcours/parcours_ros2 --json
      aigtool info sample_logs/parcours/parcours.bag --no-predict
    """
    # A short command that makes objects and frees few: the cyclic collector, run again and
    # again as the modules load and the records are made, found nothing to free but cost a
    # tenth of the command (docs/performance.md, "`aigtool info`").
    from aigtool.ingest.records import collector_paused

    with collector_paused():
        _info(log, as_json, config_path, strict, no_predict)


def _info(log: Path, as_json: bool, config_path: Path | None, strict: bool,
          no_predict: bool) -> None:
    """Print the report of `info` (the command's body)."""
    from aigtool.ingest.describe import describe_reader, report_json, report_text
    from aigtool.ingest.detect import open_log
    from aigtool.ingest.log import strict_reading
    from aigtool.ingest.msgtimes import MessageTimes

    cfg = resolve_config(config_path)
    prediction = None
    with strict_reading(strict), open_log(log, cfg=cfg) as reader:
        # one pass over the log: the message times, what the records give, and the records
        # the prediction replays
        times = MessageTimes()
        if no_predict:
            for _block in reader.record_blocks(times):
                pass
        else:
            from aigtool.build import read_records

            data = read_records(reader, times)
        report = describe_reader(log, reader, times)
    if not no_predict:
        from aigtool.chunk.predict import predict_records

        prediction = predict_records(data.ordered, log, cfg)
    if as_json:
        extra = {} if prediction is None else {"pose": prediction}
        click.echo(json.dumps({**report_json(report), **extra}, indent=2, allow_nan=False))
    else:
        text = ""
        if prediction is not None:
            from aigtool.chunk.predict import prediction_text

            text = prediction_text(prediction)
        click.echo(report_text(report, text), nl=False)
