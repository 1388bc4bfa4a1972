"""The live session's JSON line equals the report's decision_json_line, character for character."""

from __future__ import annotations

import numpy as np

from aigtool.footholds.decide import Decision
from aigtool.footholds.footmap import FootMap
from aigtool.live.lines import json_line
from aigtool.report.decisions import decision_json_line, decision_rows


def _value(rng: np.random.Generator) -> float:
    return float(rng.choice([np.nan, np.inf, -0.0, 0.0, 1e-7, 5e-7, 0.1 + 0.2, 1e22, -3.25,
                             rng.normal(0, 10), rng.uniform(-1e-5, 1e-5), 2.5e-6, 1234567.8912349]))


def test_json_line_equals_the_reports_line() -> None:
    rng = np.random.default_rng(7)
    fmap = FootMap(np.zeros((7, 7)), np.zeros((7, 7)), np.zeros(2), 0.05, (0.0, 0.1))
    for k in range(3000):
        none = rng.random() < 0.2
        d = Decision(index=int(rng.integers(0, 10**6)), t_ns=int(rng.integers(-10**12, 10**18)),
                     leg=str(rng.choice(["LF", "LM", "LR", "RF", "RM", "RR", "X\u00e9", 'a"b'])),
                     nominal_m=np.array([_value(rng) for _ in range(3)]),
                     chosen_m=np.full(3, np.nan) if none else
                     np.array([_value(rng) for _ in range(3)]),
                     cred_l=_value(rng), scan_request=bool(rng.random() < 0.5),
                     n_defined=int(rng.integers(0, 50)), n_cells=49,
                     chosen_cell=None if none else (1, 2), foot_map=fmap,
                     step_xy_m=np.array([_value(rng), _value(rng)]))
        with np.errstate(invalid="ignore"):  # inf - inf in the reference's lift_m
            ref = decision_json_line(decision_rows([d])[0])
        assert json_line(d) == ref, k
