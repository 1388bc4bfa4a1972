"""A decision's JSON line written from the decision itself, the bytes of ``decision_json_line``.

:func:`aigtool.report.decisions.decision_json_line` of :func:`~aigtool.report.decisions.
decision_rows` builds a dict per decision and sorts its keys in ``json.dumps``; before every
leg's step that is about a fifth of the session's time to the line (docs/performance.md,
"Live: where the latency goes"). :func:`json_line` writes the same characters directly: the
keys in their sorted order, each float as ``json.dumps`` writes ``round(v, 6)``
(``float.__repr__``), a non-finite one as ``null``. ``tests/live/test_lines.py`` checks it
against the report's function.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.footholds import Decision

__all__ = ["json_line"]


def _num(v: float) -> str:
    return float.__repr__(round(v, 6)) if math.isfinite(v) else "null"


def json_line(d: Decision) -> str:
    """Return ``decision_json_line(decision_rows([d])[0])``: one decision as one JSON line."""
    nx, ny, nz = d.nominal_m.tolist()
    cx, cy, cz = d.chosen_m.tolist()
    sx, sy = d.step_xy_m.tolist()[:2]
    leg = d.leg if d.leg.isalnum() and d.leg.isascii() else json.dumps(d.leg)[1:-1]
    return (f'{{"chosen_x":{_num(cx)},"chosen_y":{_num(cy)},"chosen_z":{_num(cz)},'
            f'"cred_L":{_num(d.cred_l)},"foothold":"{d.foothold}",'
            f'"height_m":{_num(cz)},"index":{int(d.index)},"leg":"{leg}",'
            f'"lift_x":{_num(nx - sx)},"lift_y":{_num(ny - sy)},"lift_z":{_num(nz - 0.0)},'
            f'"n_cells":{int(d.n_cells)},"n_defined":{int(d.n_defined)},'
            f'"nominal_x":{_num(nx)},"nominal_y":{_num(ny)},"nominal_z":{_num(nz)},'
            f'"scan_request":{"true" if d.scan_request else "false"},"t_ns":{int(d.t_ns)}}}')
