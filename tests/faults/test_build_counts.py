"""What `build` says of its log: the damage notes (item 5) and messages against records (item 19).

Issue 10: a cut log is read up to the damage, and the notes that say where (the byte offset, the
bytes skipped, the log time lost) must reach summary.json and the printed summary, not only
`aigtool info`. And `build` counted 74,402 records where `info` says 74,401 messages: both are
right (the one /tf_static message holds two transforms), and the build now says so.
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import pytest
from click.testing import CliRunner

from aigtool.cli import cli
from aigtool.config import Config
from aigtool.ingest.detect import open_log
from aigtool.sim.outputs import write_outputs
from aigtool.sim.simulate import settings_from_config, simulate

LOST = re.compile(r"byte [\d,]+: .*: [\d,]+ bytes skipped, log time \d+ to \d+ ns lost")


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12-second parcours walk as MCAP and serial capture."""
    cfg = Config()
    out = tmp_path_factory.mktemp("sim") / "walk"
    sim = simulate(settings_from_config(cfg, "parcours", duration_s=12.0), cfg)
    write_outputs(sim, out, ("mcap", "serial"), cfg=cfg)
    return out


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """Return (offset, end) of every MCAP Chunk record (op 6), walking the records."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 2:  # Footer
            break
        if op == 6:
            out.append((pos, pos + 9 + length))
        pos += 9 + length
    return out


def build(log: Path, out: Path) -> tuple[str, dict]:
    r = CliRunner().invoke(cli, ["build", str(log), "-o", str(out)])
    assert r.exit_code == 0, r.output
    return r.stdout, json.loads((out / "summary.json").read_text())


def test_the_damage_of_a_cut_log_is_in_summary_json_and_the_printed_summary(
        logs: Path, tmp_path: Path) -> None:
    whole = next(logs.glob("*.mcap")).read_bytes()
    start, end = _chunks(whole)[-1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(whole[:(start + end) // 2])  # inside a chunk: its time range is lost
    printed, s = build(cut, tmp_path / "out")
    notes = s["log"]["notes"]
    assert any(LOST.search(n) for n in notes), notes
    assert s["log"]["bytes_skipped"] > 0
    for note in notes:
        assert f"defects    {note}" in printed.splitlines()


def test_an_intact_log_has_no_notes(logs: Path, tmp_path: Path) -> None:
    printed, s = build(next(logs.glob("*.mcap")), tmp_path / "out")
    assert s["log"]["notes"] == []
    assert "defects" not in printed


def test_build_says_why_its_records_are_not_the_messages_info_counts(
        logs: Path, tmp_path: Path) -> None:
    log = next(logs.glob("*.mcap"))
    with open_log(log, cfg=Config()) as reader:
        messages = reader.message_count  # what `aigtool info` prints
        tf_static = next(t.count for t in reader.topics if t.name == "/tf_static")
    assert tf_static == 1
    printed, s = build(log, tmp_path / "out")
    assert s["log"]["messages"] == messages
    assert s["log"]["records"] == messages + 1
    assert s["log"]["records_note"] == "/tf_static: 2 records from 1 message"
    assert f"{messages} messages, {messages + 1} records)" in printed
    assert "records    /tf_static: 2 records from 1 message" in printed


def test_a_serial_capture_says_which_frames_give_several_records(
        logs: Path, tmp_path: Path) -> None:
    log = next(logs.glob("*.serial"))
    with open_log(log, cfg=Config()) as reader:
        frames = {t.name: t.count for t in reader.topics}
    _, s = build(log, tmp_path / "out")
    note = s["log"]["records_note"]
    # a foot frame gives one force per leg; a range frame its Range and the head's JointState
    assert f"feet: {6 * frames['feet']:,} records from {frames['feet']:,} frames" in note
    assert f"laser: {2 * frames['laser']:,} records from {frames['laser']:,} frames" in note
    assert "encoders" not in note and "imu" not in note
    assert s["log"]["records"] == sum(frames.values()) + 5 * frames["feet"] + frames["laser"] \
        + frames["ir"]
