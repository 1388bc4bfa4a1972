"""Foothold decisions as files: ``decisions.csv``, ``footholds.aig``, JSON, a table, a PNG.

``decisions.csv`` holds one row per lift-off decision in time order, columns exactly
:data:`COLUMNS` (metres, world frame ``odom``; ``lift_*`` is P_a, the lifting foot's sole at
lift-off, and ``nominal_* = lift_* + step`` is P_v, so ``nominal_z`` is the lifting foot's
height; ``chosen_*`` and ``height_m`` empty when no cell of L is defined; ``scan_request``
``true``/``false``; ``foothold`` ``chosen`` or ``none``). A file of an older build, without the
``lift_*`` columns, reads with them NaN. Numbers are written with fixed decimals (6 for metres
and credibility), so the bytes are deterministic.

``footholds.aig`` (the ``.aig`` container of :func:`aigtool.report.files.save_map`) holds layers
``footmap/elevation_m`` float32 (N, n, n), ``footmap/credibility`` float32 (N, n, n),
``footmap/origin_xy_m`` float64 (N, 2) (minimum corner of cell [0, 0]), ``footmap/chosen_cell``
int64 (N, 2) (-1 for none) and meta ``{"footmap": {"cell_m", "n", "count", "footholds": the
config section}, "provenance": ...}``. Foot-map arrays are indexed ``[i, j]`` = ``[x, y]``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from aigtool.config import LEG_NAMES, FootholdConfig
from aigtool.errors import DecisionsError
from aigtool.report.files import load_map

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.footholds import Decision

__all__ = ["COLUMNS", "NO_LEGS", "NO_LIFTOFF", "DecisionsError", "decision_counts",
           "decision_json_line", "decision_rows", "decisions_csv", "decisions_json",
           "decisions_table", "footholds_layers", "load_foot_maps", "load_foot_maps_and_settings",
           "no_decisions_reason", "read_decisions_csv", "write_decision_png"]

COLUMNS = ("index", "t_ns", "leg", "lift_x", "lift_y", "lift_z", "nominal_x", "nominal_y",
           "nominal_z", "chosen_x", "chosen_y", "chosen_z", "height_m", "cred_L", "scan_request",
           "n_defined", "n_cells", "foothold")
"""The columns of ``decisions.csv``, in order."""
_COLUMNS_WITHOUT_LIFT = tuple(c for c in COLUMNS if not c.startswith("lift_"))
"""The columns of a ``decisions.csv`` written before the lift-off position was recorded; read
with ``lift_*`` NaN."""
_FLOAT_COLUMNS = ("lift_x", "lift_y", "lift_z", "nominal_x", "nominal_y", "nominal_z", "chosen_x",
                  "chosen_y", "chosen_z", "height_m", "cred_L")
_INT_COLUMNS = ("index", "t_ns", "n_defined", "n_cells")


Row = dict[str, Any]


def decision_rows(decisions: Sequence[Decision]) -> list[Row]:
    """Return one dict per decision with the :data:`COLUMNS` as keys (floats NaN when none)."""
    rows = []
    for d in decisions:
        rows.append({
            "index": d.index, "t_ns": d.t_ns, "leg": d.leg,
            "lift_x": float(d.lift_m[0]), "lift_y": float(d.lift_m[1]),
            "lift_z": float(d.lift_m[2]),
            "nominal_x": float(d.nominal_m[0]), "nominal_y": float(d.nominal_m[1]),
            "nominal_z": float(d.nominal_m[2]), "chosen_x": float(d.chosen_m[0]),
            "chosen_y": float(d.chosen_m[1]), "chosen_z": float(d.chosen_m[2]),
            "height_m": d.height_m, "cred_L": d.cred_l, "scan_request": d.scan_request,
            "n_defined": d.n_defined, "n_cells": d.n_cells, "foothold": d.foothold})
    return rows


def _fmt(v: float) -> str:
    return "" if not math.isfinite(v) else f"{v:.6f}"


def decisions_csv(rows: Sequence[Row]) -> str:
    """Return the text of ``decisions.csv`` for `rows` (header line, ``\\n`` line ends)."""
    out = [",".join(COLUMNS)]
    for r in rows:
        cells = []
        for c in COLUMNS:
            v = r[c]
            if c in _FLOAT_COLUMNS:
                cells.append(_fmt(float(v)))
            elif c == "scan_request":
                cells.append("true" if v else "false")
            else:
                cells.append(str(v))
        out.append(",".join(cells))
    return "\n".join(out) + "\n"


def decisions_json(rows: Sequence[Row], meta: Mapping[str, Any] | None = None) -> str:
    """Return ``{"decisions": [...], **meta}`` as indented JSON (NaN written as null)."""
    obj: dict[str, Any] = dict(meta or {})
    obj["decisions"] = [_json_row(r) for r in rows]
    return json.dumps(obj, indent=2, sort_keys=True) + "\n"


def _json_row(r: Row) -> dict[str, Any]:
    return {c: (None if isinstance(r[c], float) and not math.isfinite(r[c]) else
                round(r[c], 6) if isinstance(r[c], float) else r[c]) for c in COLUMNS}


def decision_json_line(row: Row) -> str:
    """Return one decision as a one-line JSON object, the keys of ``--format json``'s entries."""
    return json.dumps(_json_row(row), sort_keys=True, separators=(",", ":"))


def decisions_table(rows: Sequence[Row]) -> str:
    """Return a fixed-width table of `rows`, one line per decision, for the terminal."""
    head = (f"{'index':>5} {'t_s':>9} {'leg':<3} {'nominal x y z [m]':>23} "
            f"{'chosen x y z [m]':>23} {'cred_L':>6} {'scan':<4} {'defined':>7}")
    lines = [head]

    def xyz(x: float, y: float, z: float) -> str:
        if not math.isfinite(x):
            return f"{'none':>23}"
        return f"{x:7.3f} {y:7.3f} {z:7.3f}"

    for r in rows:
        lines.append(f"{r['index']:>5} {r['t_ns'] * 1e-9:9.3f} {r['leg']:<3} "
                     f"{xyz(r['nominal_x'], r['nominal_y'], r['nominal_z'])} "
                     f"{xyz(r['chosen_x'], r['chosen_y'], r['chosen_z'])} "
                     f"{r['cred_L']:6.3f} {'yes' if r['scan_request'] else 'no':<4} "
                     f"{r['n_defined']:>3}/{r['n_cells']}")
    return "\n".join(lines) + "\n"


NO_LEGS = "no legs in this log: no foothold decisions"
"""What a build of a log without legs (no foot force readings) says about its footholds."""
NO_LIFTOFF = "no lift-off in this log: no foothold decisions"
"""What a build of a legged log in which no leg lifted says about its footholds."""


def no_decisions_reason(summary: Mapping[str, Any] | None) -> str | None:
    """Return why a build has no foothold decisions (:data:`NO_LEGS`, :data:`NO_LIFTOFF`).

    None when the build has decisions or its ``summary.json`` (`summary`) cannot tell.

    Examples
    --------
    >>> no_decisions_reason({"footholds": {"decisions": 0}, "liftoffs": 0,
    ...                      "sensors": {"foot": {"readings": 0}}})
    'no legs in this log: no foothold decisions'
    """
    if not isinstance(summary, Mapping):
        return None
    footholds = summary.get("footholds")
    if not isinstance(footholds, Mapping) or footholds.get("decisions") != 0:
        return None
    sensors = summary.get("sensors")
    foot = sensors.get("foot") if isinstance(sensors, Mapping) else None
    readings = foot.get("readings", 0) if isinstance(foot, Mapping) else 0
    return NO_LIFTOFF if readings or summary.get("liftoffs") else NO_LEGS


def decision_counts(decisions: Sequence[Decision]) -> dict[str, Any]:
    """Return the counts for ``summary.json``: decisions, chosen, none, scan requests, per leg."""
    per_leg = {leg: sum(1 for d in decisions if d.leg == leg) for leg in LEG_NAMES}
    return {"decisions": len(decisions),
            "chosen": sum(1 for d in decisions if d.foothold == "chosen"),
            "none": sum(1 for d in decisions if d.foothold == "none"),
            "scan_requests": sum(1 for d in decisions if d.scan_request),
            "per_leg": per_leg}


def footholds_layers(decisions: Sequence[Decision], cfg: FootholdConfig,
                     provenance: Mapping[str, str] | None = None, *, n_cells: int
                     ) -> tuple[dict[str, npt.NDArray[Any]], dict[str, Any]]:
    """Return the layers and meta of ``footholds.aig`` (see the module docstring).

    `n_cells` is the side of a foot map in cells (``aigtool.footholds.foot_map_cells``), given
    by the caller so that the layers have their shape even when there is no decision.
    """
    n = n_cells
    k = len(decisions)
    elev = np.full((k, n, n), np.nan, dtype=np.float32)
    cred = np.zeros((k, n, n), dtype=np.float32)
    origin = np.zeros((k, 2), dtype=np.float64)
    chosen = np.full((k, 2), -1, dtype=np.int64)
    for i, d in enumerate(decisions):
        elev[i] = d.foot_map.elevation_m
        cred[i] = d.foot_map.credibility
        origin[i] = d.foot_map.origin_xy_m
        if d.chosen_cell is not None:
            chosen[i] = d.chosen_cell
    layers: dict[str, npt.NDArray[Any]] = {"footmap/elevation_m": elev, "footmap/credibility": cred,
              "footmap/origin_xy_m": origin, "footmap/chosen_cell": chosen}
    meta: dict[str, Any] = {"footmap": {"cell_m": float(cfg.cell_m), "n": n, "count": k,
                                        "footholds": dataclasses.asdict(cfg)}}
    if provenance is not None:
        meta["provenance"] = dict(provenance)
    return layers, meta


def read_decisions_csv(path: str | os.PathLike[str]) -> list[Row]:
    """Return the rows of a ``decisions.csv`` (typed: ints, floats with NaN, bool, str).

    Raises
    ------
    DecisionsError
        Missing or unreadable file, wrong header, or a bad value (names the line and column).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DecisionsError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DecisionsError(f"{path}: cannot read: {exc}") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    names = None if header is None else tuple(h.strip() for h in header)
    if names not in (COLUMNS, _COLUMNS_WITHOUT_LIFT):
        raise DecisionsError(f"{path}: line 1: expected header {','.join(COLUMNS)}, found "
                             f"{'nothing' if header is None else ','.join(header)[:200]}")
    assert names is not None
    legs = set(LEG_NAMES)
    rows: list[Row] = []
    for line_no, cells in enumerate(reader, start=2):
        if not cells:
            continue
        if len(cells) != len(names):
            raise DecisionsError(f"{path}: line {line_no}: expected {len(names)} values, "
                                 f"found {len(cells)}")
        row: Row = {"lift_x": math.nan, "lift_y": math.nan, "lift_z": math.nan}
        for c, raw in zip(names, cells, strict=True):
            v = raw.strip()
            try:
                if c in _INT_COLUMNS:
                    row[c] = int(v)
                elif c in _FLOAT_COLUMNS:
                    row[c] = float(v) if v != "" else math.nan
                elif c == "scan_request":
                    if v.lower() not in ("true", "false"):
                        raise ValueError(f"expected true or false, found {v!r}")
                    row[c] = v.lower() == "true"
                elif c == "leg":
                    if v not in legs:
                        raise ValueError(f"expected a leg of {', '.join(LEG_NAMES)}, found {v!r}")
                    row[c] = v
                elif c == "foothold":
                    if v not in ("chosen", "none"):
                        raise ValueError(f"expected chosen or none, found {v!r}")
                    row[c] = v
                else:
                    row[c] = v
            except ValueError as exc:
                msg = str(exc) if str(exc).startswith("expected") else \
                    f"expected a number, found {v!r}"
                raise DecisionsError(f"{path}: line {line_no}, column {c}: {msg}") from None
        if row["foothold"] == "chosen" and not all(
                math.isfinite(row[f"chosen_{a}"]) for a in "xyz"):
            raise DecisionsError(f"{path}: line {line_no}: foothold 'chosen' but chosen_x/y/z "
                                 f"are not all numbers")
        if not (math.isfinite(row["nominal_x"]) and math.isfinite(row["nominal_y"])):
            raise DecisionsError(f"{path}: line {line_no}: nominal_x/y must be numbers")
        rows.append(row)
    return rows


def load_foot_maps(path: str | os.PathLike[str]) -> tuple[dict[str, npt.NDArray[Any]], float]:
    """Return the ``footmap/*`` layers of a ``footholds.aig`` and its cell size in metres.

    Raises
    ------
    MapFileError
        The file is not a readable map file.
    DecisionsError
        A layer or the cell size is missing or has the wrong shape.
    """
    layers, cell_m, _ = load_foot_maps_and_settings(path)
    return layers, cell_m


def load_foot_maps_and_settings(path: str | os.PathLike[str]
                                ) -> tuple[dict[str, npt.NDArray[Any]], float, dict[str, Any]]:
    """Return :func:`load_foot_maps`' layers and cell size, and the ``[footholds]`` settings
    the file was made with (empty if it records none), from one read of the file.

    Raises
    ------
    MapFileError, DecisionsError
        As :func:`load_foot_maps`.
    """
    layers, meta = load_map(path)
    fm = meta.get("footmap")
    if not isinstance(fm, Mapping) or "cell_m" not in fm:
        raise DecisionsError(f"{path}: meta 'footmap' with 'cell_m' missing")
    want = {"footmap/elevation_m": 3, "footmap/credibility": 3, "footmap/origin_xy_m": 2}
    for name, ndim in want.items():
        if name not in layers or layers[name].ndim != ndim:
            raise DecisionsError(f"{path}: layer '{name}' with {ndim} axes missing")
    k = layers["footmap/elevation_m"].shape[0]
    if layers["footmap/credibility"].shape != layers["footmap/elevation_m"].shape or \
            layers["footmap/origin_xy_m"].shape != (k, 2):
        raise DecisionsError(f"{path}: footmap layers disagree in shape")
    settings = fm.get("footholds")
    return ({k2: v for k2, v in layers.items() if k2.startswith("footmap/")}, float(fm["cell_m"]),
            dict(settings) if isinstance(settings, Mapping) else {})


def write_decision_png(*args: Any, **kwargs: Any) -> Path:
    """Return the path written by :func:`aigtool.report.footplot.write_decision_png`."""
    from aigtool.report.footplot import write_decision_png as write

    return write(*args, **kwargs)
