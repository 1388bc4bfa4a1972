"""Closed-loop outcomes (outcomes.csv): shares per policy and step kind, and the map lift.

A closed-loop run (``aigtool simulate --closed-loop``, docs/simulator.md) writes one row per
step: what the foot met in the true terrain. This module reads those files and reports, per
policy, the share of each outcome over all steps, the non-level steps and each step kind
(level, up, down, edge), the share of steps with a scan request and the time waited for scans,
and the *map lift*: a policy's share of steps as expected minus the ``blind`` policy's on the
same steps (the k-th step of each leg, same course, seed and noise) -- what the map is worth
(docs/metrics.md, "Closed loop").
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from aigtool.errors import AigtoolError
from aigtool.report.builddir import BuildDir

__all__ = ["KINDS", "OUTCOMES", "find_outcomes", "outcome_report", "outcome_table",
           "read_outcomes"]

KINDS = ("level", "up", "down", "edge")
OUTCOMES = ("expected", "collision", "stumble", "early")
_NEEDED = ("policy", "leg", "kind", "outcome", "request", "scan_s")


def read_outcomes(path: str | Path) -> list[dict[str, str]]:
    """Return the rows of an outcomes.csv.

    Raises
    ------
    AigtoolError
        Missing, unreadable, or without the needed columns, or a row with an unknown kind or
        outcome (the message names the file and the line).
    """
    p = Path(path)
    try:
        with p.open(newline="", encoding="ascii") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in _NEEDED if c not in (reader.fieldnames or [])]
            if missing:
                raise AigtoolError(f"{p}: not an outcomes.csv (no column {', '.join(missing)})")
            rows = list(reader)
    except (OSError, UnicodeDecodeError) as exc:
        raise AigtoolError(f"{p}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    for n, r in enumerate(rows, start=2):
        if r["kind"] not in KINDS or r["outcome"] not in OUTCOMES:
            raise AigtoolError(f"{p}, line {n}: unknown kind {r['kind']!r} or outcome "
                               f"{r['outcome']!r}")
    return rows


def find_outcomes(build_dir: str | Path) -> list[Path]:
    """Return the outcomes.csv of the log a build was made from, and of its sibling policies.

    The log's directory (summary.json ``log.path``) holds outcomes.csv for a closed-loop run;
    a run of several policies has one directory per policy side by side, and all of them are
    returned (the one of the build's log first). Empty when there is none.
    """
    try:
        summary = BuildDir(build_dir).summary_if_any() or {}
        log = Path(summary["log"]["path"])
    except (KeyError, TypeError):
        return []
    own = log.parent / "outcomes.csv"
    if not own.is_file():
        return []
    siblings = sorted(p for p in log.parent.parent.glob("*/outcomes.csv")
                      if p.resolve() != own.resolve())
    return [own, *siblings]


def _shares(rows: Sequence[Mapping[str, str]]) -> dict[str, Any]:
    n = len(rows)
    out: dict[str, Any] = {"steps": n}
    for o in OUTCOMES:
        k = sum(1 for r in rows if r["outcome"] == o)
        out[o] = round(k / n, 4) if n else None
    return out


def _keyed(rows: Sequence[Mapping[str, str]]) -> dict[tuple[str, int], Mapping[str, str]]:
    seen: dict[str, int] = {}
    out: dict[tuple[str, int], Mapping[str, str]] = {}
    for r in rows:
        k = seen.get(r["leg"], 0)
        seen[r["leg"]] = k + 1
        out[(r["leg"], k)] = r
    return out


def outcome_report(paths: Sequence[str | Path]) -> dict[str, Any]:
    """Return the closed-loop report of the outcomes.csv files `paths` (JSON-able).

    ``policies.<name>``: outcome shares over ``all`` steps, ``non_level`` ones and each kind
    (``by_kind``), ``scan_request_share`` and ``scan_wait_s``. ``map_lift.<name>``: the
    expected share minus blind's on the same steps, ``all`` and ``non_level`` (by the kind of
    blind's step), when a blind run is among the files.
    """
    by_policy: dict[str, list[dict[str, str]]] = {}
    for p in paths:
        for r in read_outcomes(p):
            by_policy.setdefault(r["policy"], []).append(r)
    rep: dict[str, Any] = {"files": [str(p) for p in paths], "policies": {}}
    for name, rows in by_policy.items():
        non_level = [r for r in rows if r["kind"] != "level"]
        rep["policies"][name] = {
            "all": _shares(rows), "non_level": _shares(non_level),
            "by_kind": {k: _shares([r for r in rows if r["kind"] == k]) for k in KINDS},
            "scan_request_share": round(sum(r["request"] == "true" for r in rows)
                                        / len(rows), 4) if rows else None,
            "scan_wait_s": round(sum(float(r["scan_s"]) for r in rows if r["scan_s"]), 3),
        }
    blind = by_policy.get("blind")
    if blind is not None:
        base = _keyed(blind)
        lift: dict[str, Any] = {}
        for name, rows in by_policy.items():
            if name == "blind":
                continue
            pairs = [(r, base[k]) for k, r in _keyed(rows).items() if k in base]
            nl = [(a, b) for a, b in pairs if b["kind"] != "level"]
            lift[name] = {"all": _lift(pairs), "non_level": _lift(nl), "steps": len(pairs),
                          "non_level_steps": len(nl)}
        rep["map_lift"] = lift
    return rep


def _lift(pairs: Sequence[tuple[Mapping[str, str], Mapping[str, str]]]) -> float | None:
    if not pairs:
        return None
    a = sum(r["outcome"] == "expected" for r, _ in pairs)
    b = sum(r["outcome"] == "expected" for _, r in pairs)
    return round((a - b) / len(pairs), 4)


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def outcome_table(rep: Mapping[str, Any]) -> str:
    """Return the closed-loop report as a text table (one line per policy and step set)."""
    lines = ["closed loop (outcomes.csv): steps, as expected / collision / stumble / early"]
    for name, p in rep["policies"].items():
        for label, s in [("all", p["all"]), ("non-level", p["non_level"]),
                         *((k, p["by_kind"][k]) for k in KINDS)]:
            lines.append(f"  {name:<6} {label:<9} {s['steps']:>5}  " + " / ".join(
                _pct(s[o]) for o in OUTCOMES))
        lines.append(f"  {name:<6} scan requests {_pct(p['scan_request_share'])} of the steps, "
                     f"{p['scan_wait_s']:g} s waited for scans")
    for name, lf in rep.get("map_lift", {}).items():
        def pts(v: float | None) -> str:
            return "-" if v is None else f"{100 * v:+.1f} points"
        lines.append(f"  map lift {name} - blind: all {pts(lf['all'])} ({lf['steps']} steps), "
                     f"non-level {pts(lf['non_level'])} ({lf['non_level_steps']} steps)")
    return "\n".join(lines)
