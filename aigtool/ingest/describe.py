"""What a log holds, for `aigtool info`: :func:`describe_log`, as text or JSON.

One pass over the log gives both halves: the message times of every topic (counts, rates, gaps
over 1 s), gathered while the records are decoded (:class:`~aigtool.ingest.log.MessageTimes`),
and what the records give (what each used topic really gives, messages skipped and why, header
stamps going backwards). The description is a plain data structure; the command
prints it (:func:`report_text`) or dumps it as JSON (:func:`report_json`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool.config import Config
from aigtool.ingest.detect import open_log
from aigtool.ingest.log import LogReader
from aigtool.ingest.msgtimes import MessageTimes
from aigtool.sensors import RANGE, kinds_of

#: A silence longer than this (and than twice the topic's period) is reported as a gap.
GAP_NS = 1_000_000_000
#: Gaps listed per topic in the report (all are counted), and in the text output.
MAX_GAPS_LISTED = 5
TEXT_GAPS_LISTED = 5

# The point sensors' group: the kinds read from sensor_msgs/Range (the sensor registry).
_RANGES = " / ".join(s.label for s in kinds_of(RANGE)) + " ranges"

# Record type -> the sensor group `aigtool info` lists it under, in display order.
SENSOR_GROUPS: dict[str, str] = {
    "Range": _RANGES,
    "LaserScan": "laser scans",
    "PointCloud": "point clouds",
    "FootForce": "foot forces",
    "JointState": "joint states",
    "Imu": "IMU",
    "Transform": "TF",
    "Odometry": "odometry",
    "ScanRequest": "scan requests",
    "Range+JointState": _RANGES,
}

MIN_RATE_SPAN_NS = 1_000_000
"""A topic whose stamps span less than this (1 ms) has no meaningful rate: ``info`` shows "-"."""


@dataclass
class Gap:
    """A silence of more than :data:`GAP_NS` on one topic (log times, ns)."""

    topic: str
    from_ns: int
    to_ns: int

    @property
    def seconds(self) -> float:
        """Return the length of the gap in seconds."""
        return (self.to_ns - self.from_ns) / 1e9


@dataclass
class TopicReport:
    """One topic (or serial frame type) of the log, as `aigtool info` shows it."""

    name: str
    msgtype: str
    count: int
    encoding: str
    connections: int
    definition: str
    first_ns: int | None = None
    last_ns: int | None = None
    rate_hz: float | None = None
    use: str = ""
    reason: str = ""
    messages_used: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    gaps: int = 0
    longest_gap_s: float = 0.0


@dataclass
class LogReport:
    """Everything `aigtool info` reports about one log."""

    path: str
    format: str
    detail: str
    size_bytes: int
    start_ns: int | None
    end_ns: int | None
    message_count: int
    topics: list[TopicReport]
    bytes_skipped: int = 0
    crc_errors: int = 0
    frames_decoded: int = 0
    time_backwards: int = 0
    gaps: list[Gap] = field(default_factory=list)
    gap_count: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last message, seconds (0 for an empty log)."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9

    def used(self) -> dict[str, list[TopicReport]]:
        """Return the used topics grouped by sensor, in :data:`SENSOR_GROUPS` order."""
        groups: dict[str, list[TopicReport]] = {}
        for name in dict.fromkeys(SENSOR_GROUPS.values()):
            members = [t for t in self.topics
                       if t.use and SENSOR_GROUPS.get(t.use.split()[0]) == name]
            if members:
                groups[name] = members
        return groups

    def ignored(self) -> list[TopicReport]:
        """Return the topics aigtool does not use, each with its reason."""
        return [t for t in self.topics if not t.use]


def find_gaps(topic: str, t_ns: NDArray[np.int64]) -> list[Gap]:
    """Return the gaps of one topic: silences over 1 s that are also over twice its usual period.

    Parameters
    ----------
    topic : str
        Named in the gaps.
    t_ns : ndarray of int64, shape (N,)
        Log times of the topic's messages, ns, in time order.

    Notes
    -----
    The second condition keeps a 1 Hz topic (a battery state, a diagnostics message), whose
    messages are naturally ~1 s apart, from reporting a gap at every message; the period is the
    median interval.
    """
    if t_ns.size < 2:
        return []
    dt = np.diff(t_ns)
    limit = max(GAP_NS, 2 * float(np.median(dt)))
    idx = np.flatnonzero(dt > limit)
    return [Gap(topic, int(t_ns[i]), int(t_ns[i + 1])) for i in idx.tolist()]


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in sorted(path.rglob("*")) if p.is_file())
    return os.path.getsize(path)


def describe_log(path: str | os.PathLike[str], *, cfg: Config | None = None) -> LogReport:
    """Return what the log at `path` holds: topics, rates, sensors used and ignored, defects.

    Raises
    ------
    IngestError
        The log cannot be opened or read (the reason in one line), or is not a log.
    """
    cfg = cfg if cfg is not None else Config()
    p = Path(path)
    with open_log(p, cfg=cfg) as log:
        times = MessageTimes()
        for _block in log.record_blocks(times):
            pass
        return describe_reader(p, log, times)


def describe_reader(path: Path, log: LogReader, times: MessageTimes) -> LogReport:
    """Return the report of the log at `path`, open as `log`, its records just read.

    `times` is what the record pass (:meth:`LogReader.record_blocks`) gathered: one pass over
    the log gives the rates and gaps and what each topic's records gave.
    """
    arrays = times.arrays()
    first = {k: int(v[0]) for k, v in arrays.items()}
    last = {k: int(v[-1]) for k, v in arrays.items()}
    counts = {k: len(v) for k, v in arrays.items()}
    gaps: list[Gap] = []
    gap_count: dict[str, int] = {}
    longest: dict[str, float] = {}
    for topic, a in arrays.items():
        for g in find_gaps(topic, a):
            gap_count[topic] = gap_count.get(topic, 0) + 1
            longest[topic] = max(longest.get(topic, 0.0), g.seconds)
            if gap_count[topic] <= MAX_GAPS_LISTED:
                gaps.append(g)
    topics: list[TopicReport] = []
    for ti in log.topics:
        tr = TopicReport(ti.name, ti.msgtype, ti.count, ti.encoding, ti.connections,
                         ti.definition, first.get(ti.name), last.get(ti.name), None,
                         ti.use, ti.reason)
        n = counts.get(ti.name, 0)
        if n >= 2 and tr.first_ns is not None and tr.last_ns is not None \
                and tr.last_ns - tr.first_ns >= MIN_RATE_SPAN_NS:
            tr.rate_hz = (n - 1) / ((tr.last_ns - tr.first_ns) / 1e9)
        u = log.usage.get(ti.name)
        if u is not None:
            tr.messages_used = u.records
            tr.skipped = dict(sorted(u.skipped.items()))
        if tr.use and ti.count and tr.messages_used == 0 and tr.skipped:
            # Nothing of the topic survived decoding: it is ignored, for the skip reason.
            reason = max(tr.skipped.items(), key=lambda kv: (kv[1], kv[0]))[0]
            tr.reason, tr.use = reason, ""
        tr.gaps = gap_count.get(ti.name, 0)
        tr.longest_gap_s = longest.get(ti.name, 0.0)
        topics.append(tr)
    d = log.defects
    gaps.sort(key=lambda g: (g.from_ns, g.topic))
    n_gaps = sum(gap_count.values())
    return LogReport(str(path), log.format, log.detail, _size(path), log.start_ns, log.end_ns,
                     log.message_count, topics, d.bytes_skipped, d.crc_errors,
                     d.frames_decoded, d.time_backwards, gaps, n_gaps,
                     list(d.notes))


# ---------------------------------------------------------------- output

def _utc(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    try:
        stamp = datetime.fromtimestamp(t_ns / 1e9, tz=UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3]
    except (OverflowError, OSError, ValueError):
        stamp = "out of range"
    return f"{t_ns} ns ({stamp} UTC)"


def _human_bytes(n: int) -> str:
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"  # pragma: no cover - the loop always returns


def report_json(rep: LogReport) -> dict[str, Any]:
    """Return the report as a JSON-ready dict (stable key order; times in int ns)."""
    return {
        "path": rep.path,
        "format": rep.format,
        "detail": rep.detail,
        "size_bytes": rep.size_bytes,
        "start_ns": rep.start_ns,
        "end_ns": rep.end_ns,
        "duration_s": rep.duration_s,
        "message_count": rep.message_count,
        "topics": [{
            "name": t.name, "type": t.msgtype, "count": t.count, "encoding": t.encoding,
            "connections": t.connections, "definition": t.definition,
            "first_ns": t.first_ns, "last_ns": t.last_ns, "rate_hz": t.rate_hz,
            "used": bool(t.use), "use": t.use, "reason": t.reason,
            "messages_used": t.messages_used, "skipped": t.skipped, "gaps": t.gaps,
            "longest_gap_s": t.longest_gap_s,
        } for t in rep.topics],
        "sensors": {group: [t.name for t in members] for group, members in rep.used().items()},
        "ignored": {t.name: t.reason for t in rep.ignored()},
        "defects": {
            "bytes_skipped": rep.bytes_skipped,
            "crc_errors": rep.crc_errors,
            "frames_decoded": rep.frames_decoded,
            "time_backwards": rep.time_backwards,
            "gap_count": rep.gap_count,
            "gaps": [{"topic": g.topic, "from_ns": g.from_ns, "to_ns": g.to_ns,
                      "seconds": g.seconds} for g in rep.gaps],
            "notes": rep.notes,
        },
    }


def _table(rows: list[list[str]], right: set[int]) -> list[str]:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    out = []
    for r in rows:
        cells = [c.rjust(w) if i in right else c.ljust(w)
                 for i, (c, w) in enumerate(zip(r, widths, strict=True))]
        out.append("  " + "  ".join(cells).rstrip())
    return out


def report_text(rep: LogReport, prediction: str = "") -> str:
    """Return the report as the text `aigtool info` prints.

    `prediction` (lines ending in a newline: what the build will do) goes before the defects.
    """
    lines = [rep.path,
             f"  format    {rep.format} ({rep.detail})",
             f"  size      {_human_bytes(rep.size_bytes)}",
             f"  start     {_utc(rep.start_ns)}",
             f"  end       {_utc(rep.end_ns)}",
             f"  duration  {rep.duration_s:.3f} s",
             f"  messages  {rep.message_count:,} on {len(rep.topics)} "
             f"{'frame types' if rep.format == 'serial' else 'topics'}",
             ""]
    if rep.topics:
        rows = [["TOPIC" if rep.format != "serial" else "FRAME", "TYPE", "COUNT", "RATE", "USE"]]
        for t in rep.topics:
            rate = f"{t.rate_hz:.1f} Hz" if t.rate_hz is not None else "-"
            use = t.use or "ignored"
            if t.use and t.skipped:
                use += f" ({sum(t.skipped.values()):,} skipped)"
            rows.append([t.name, t.msgtype or "?", f"{t.count:,}", rate, use])
        lines += _table(rows, {2, 3})
        lines.append("")
    used = rep.used()
    lines.append("used for mapping" if used else "used for mapping: nothing")
    for group, members in used.items():
        lines.append(f"  {group}: {', '.join(t.name for t in members)}")
    ignored = rep.ignored()
    if ignored:
        lines.append("")
        lines.append("ignored")
        for t in ignored:
            lines.append(f"  {t.name}: {t.reason}")
    lines.append("")
    if prediction:
        lines += prediction.splitlines()
        lines.append("")
    defects = []
    if rep.bytes_skipped:
        defects.append(f"  bytes skipped: {rep.bytes_skipped:,}")
    if rep.crc_errors:
        defects.append(f"  CRC errors: {rep.crc_errors:,}")
    if rep.time_backwards:
        defects.append(f"  header stamps going backwards: {rep.time_backwards:,}")
    if rep.gap_count:
        defects.append(f"  gaps > 1 s on a topic: {rep.gap_count:,}")
        for g in rep.gaps[:TEXT_GAPS_LISTED]:
            defects.append(f"    {g.topic}: {g.seconds:.2f} s from {_utc(g.from_ns)}")
        if rep.gap_count > TEXT_GAPS_LISTED:
            defects.append(f"    ... (`--json` lists up to {MAX_GAPS_LISTED} per topic)")
    for t in rep.topics:
        for reason, n in t.skipped.items():
            defects.append(f"  {t.name}: {n:,} message(s) skipped: {reason}")
    defects += [f"  {n}" for n in rep.notes]
    lines.append("defects" if defects else "defects: none")
    lines += defects
    return "\n".join(lines) + "\n"
