"""Closed-loop outcome reports: shares per policy and kind, the map lift over blind."""

from __future__ import annotations

from pathlib import Path

import pytest

from aigtool.closedloop import OUTCOME_COLUMNS
from aigtool.errors import AigtoolError
from aigtool.report.outcomes import outcome_report, outcome_table, read_outcomes


def write(path: Path, policy: str, rows: list[tuple[str, str, str]]) -> Path:
    """rows: (leg, kind, outcome)."""
    lines = [",".join(OUTCOME_COLUMNS)]
    for i, (leg, kind, outcome) in enumerate(rows):
        lines.append(f"{i},{policy},{leg},{kind},0,1,0,0,0,0,0,0,0.0,{outcome},"
                     f"{'true' if i == 0 else 'false'},{int(i == 0)},{1.5 if i == 0 else 0},"
                     f"{i},decision")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_shares_and_map_lift(tmp_path: Path) -> None:
    aig = write(tmp_path / "a.csv", "aig", [("LF", "up", "expected"), ("LF", "level", "expected"),
                                            ("RF", "down", "early"), ("RF", "level", "expected")])
    blind = write(tmp_path / "b.csv", "blind", [("LF", "up", "stumble"),
                                                ("LF", "level", "expected"),
                                                ("RF", "down", "early"),
                                                ("RF", "level", "expected")])
    rep = outcome_report([aig, blind])
    a = rep["policies"]["aig"]
    assert a["all"] == {"steps": 4, "expected": 0.75, "collision": 0.0, "stumble": 0.0,
                        "early": 0.25}
    assert a["non_level"]["steps"] == 2 and a["non_level"]["expected"] == 0.5
    assert a["by_kind"]["up"]["expected"] == 1.0 and a["by_kind"]["edge"]["steps"] == 0
    assert a["scan_request_share"] == 0.25 and a["scan_wait_s"] == 1.5
    # same steps (k-th step of each leg): aig +1 of 4, on blind's non-level steps +1 of 2
    assert rep["map_lift"]["aig"] == {"all": 0.25, "non_level": 0.5, "steps": 4,
                                      "non_level_steps": 2}
    text = outcome_table(rep)
    assert "map lift aig - blind: all +25.0 points" in text


def test_bad_outcomes_file_names_file_and_line(tmp_path: Path) -> None:
    bad = write(tmp_path / "o.csv", "aig", [("LF", "sideways", "expected")])
    with pytest.raises(AigtoolError, match=r"o.csv, line 2: unknown kind 'sideways'"):
        read_outcomes(bad)
    (tmp_path / "x.csv").write_text("a,b\n1,2\n")
    with pytest.raises(AigtoolError, match="not an outcomes.csv"):
        read_outcomes(tmp_path / "x.csv")
