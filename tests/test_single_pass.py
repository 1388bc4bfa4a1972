"""docs/classification.md: one sweep of a tilting laser stays below cred_min; more sweeps or a
rules file that trusts a first reading classify it (the shipped rules are not loosened)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from aigtool.build import run_build
from aigtool.config import Config
from aigtool.ingest.records import LaserScan, Record, Transform
from aigtool.ingest.writers import write_log
from aigtool.rules import DEFAULT_RULES_PATH, load_rules

H_M = 0.5


def sweep_records(sweeps: int, rate_hz: int = 20, sweep_s: float = 2.0) -> list[Record]:
    """Return a 2D laser tilting 10 -> 60 degrees down (and back) over a flat floor."""
    t0 = 1_000_000_000
    out: list[Record] = [Transform(t0, "base_link", "scan_link", np.zeros(3),
                                   np.array([0.0, 0.0, 0.0, 1.0]), True)]
    n = int(sweep_s * rate_hz)
    beams = -math.pi / 4 + np.arange(181) * (math.pi / 2) / 180
    k = 0
    for s in range(sweeps):
        for i in range(n):
            t = t0 + k * (1_000_000_000 // rate_hz)
            k += 1
            frac = i / (n - 1)
            p = math.radians(10 + 50 * (frac if s % 2 == 0 else 1 - frac))
            out.append(Transform(t, "odom", "base_link", np.array([0.0, 0.0, H_M]),
                                 np.array([0.0, math.sin(p / 2), 0.0, math.cos(p / 2)])))
            r = H_M / (np.cos(beams) * math.sin(p))
            out.append(LaserScan(t + 1, "scan_link", float(beams[0]),
                                 float(beams[1] - beams[0]), 0.05, 5.0,
                                 np.where(r < 5.0, r, np.inf)))
    return out


def classified_share(tmp_path: Path, name: str, sweeps: int, rules: Path | None = None) -> float:
    cfg = Config()
    log = write_log(sweep_records(sweeps), tmp_path / f"{name}.mcap", "mcap", cfg=cfg)
    out = tmp_path / name
    run_build(log, out, cfg, load_rules(rules), force=False)
    m = json.loads((out / "summary.json").read_text())["map"]
    return float(m["cells_classified"] / m["cells_defined"])


def test_one_sweep_stays_mostly_below_cred_min(tmp_path: Path) -> None:
    assert classified_share(tmp_path, "one", 1) == pytest.approx(0.187, abs=0.01)


def test_four_sweeps_classify_it_with_the_shipped_rules(tmp_path: Path) -> None:
    assert classified_share(tmp_path, "four", 4) == 1.0


def test_a_rules_file_that_trusts_a_first_reading_classifies_one_sweep(tmp_path: Path) -> None:
    shipped = Path(DEFAULT_RULES_PATH).read_text()
    line = "IF count IS none AND quality IS high THEN k_cred IS low WEIGHT 0.5"
    assert line in shipped  # the shipped rules stay as they are
    rules = tmp_path / "single-pass.rules"
    rules.write_text(shipped.replace(line, "IF count IS none AND quality IS high THEN k_cred "
                                           "IS medium"))
    assert classified_share(tmp_path, "trusted", 1, rules) == 1.0
