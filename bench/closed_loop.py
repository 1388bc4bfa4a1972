"""Benchmark: closed-loop stepping -- does the map make the robot step better?

Every course (stairs, blocks, parcours) is walked in the closed loop (docs/simulator.md,
"Closed loop") under the policies aig, feet and blind, with the same seeds and noise, and the
outcomes of the steps are counted: the share as expected on the non-level steps, collisions
and stumbles, the lead of aig over feet, and the share of steps with a scan request on the
parcours. The paper's own figures (IV: 65 % as expected, 5 % collisions, 30 % early positives
on upward steps) are set beside aig's upward steps.

Usage::

    python bench/closed_loop.py [--seeds 0,1,2] [--duration S] [--courses stairs,blocks,parcours]
                                [--no-write]

``--duration`` shortens every course (default: each course's whole walk, 110-130 s; the
three seeds then take about 25 minutes on one core; ``--duration 45``, the run in
docs/metrics.md, about 10). Prints the table and, as its last line,
``closed-loop: aig non-level expected X %, collisions Y %, aig-feet Z points, scan share W %``;
rewrites the section "## Closed loop" of docs/metrics.md unless --no-write. Tests never depend
on these figures.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from typing import Any

from common import REPO, machine

sys.path.insert(0, str(REPO))

from aigtool.closedloop import StepOutcome, run_closed_loop  # noqa: E402
from aigtool.config import load_config  # noqa: E402
from aigtool.rules import load_rules  # noqa: E402
from aigtool.sim.policies import POLICIES  # noqa: E402
from aigtool.sim.simulate import settings_from_config  # noqa: E402

SECTION = "## Closed loop"
POLICY_NAMES = ("aig", "paper", "feet", "blind")
"""aig as configured (default: the edge margin), paper (eq. 5 as published), feet, blind."""
PAPER_UP = (65.0, 5.0, 30.0)  # paper IV, upward steps: expected, collision, early


def share(steps: Sequence[StepOutcome], *outcomes: str) -> float:
    """Return the percentage of `steps` whose outcome is one of `outcomes` (NaN if none)."""
    if not steps:
        return float("nan")
    return 100.0 * sum(s.outcome in outcomes for s in steps) / len(steps)


def run(courses: Sequence[str], seeds: Sequence[int], duration: float | None,
        policies: Sequence[str] = POLICY_NAMES) -> dict[tuple[str, str], list[Any]]:
    """Return the results per (course, policy): one per seed."""
    cfg = load_config(None)
    rules = load_rules(None)
    out: dict[tuple[str, str], list[Any]] = {}
    for course in courses:
        for seed in seeds:
            st = settings_from_config(cfg, course, seed=seed, duration_s=duration)
            for name in policies:
                t0 = time.perf_counter()
                res = run_closed_loop(st, cfg, rules, POLICIES[name])
                out.setdefault((course, name), []).append(res)
                print(f"{course} seed {seed} {name}: {len(res.steps)} steps, "
                      f"{res.stats['expected']} as expected, "
                      f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return out


def table(results: dict[tuple[str, str], list[Any]], courses: Sequence[str],
          seeds: Sequence[int], duration: float | None,
          policies: Sequence[str] = POLICY_NAMES) -> tuple[str, str]:
    """Return the markdown section and the last line."""
    def steps(course: str | None, name: str) -> list[StepOutcome]:
        return [s for (c, n), rs in results.items() if n == name and course in (None, c)
                for r in rs for s in r.steps]

    lines = [SECTION, "",
             "Measured with `python bench/closed_loop.py"
             + (f" --duration {duration:g}" if duration else "")
             + (f" --policies {','.join(policies)}" if tuple(policies) != POLICY_NAMES else "")
             + f" --seeds {','.join(map(str, seeds))}` ({machine()}); courses "
             + ", ".join(courses) + ", each walked under every policy with the same seed and "
             "noise (docs/simulator.md, Closed loop).", "",
             "| course | policy | steps | non-level | non-level as expected | collisions + "
             "stumbles | early | steps with a scan request | waited for scans |",
             "|---|---|---|---|---|---|---|---|---|"]
    for course in [*courses, None]:
        for name in policies:
            all_s = steps(course, name)
            nl = [s for s in all_s if s.kind != "level"]
            rs = [r for (c, n), rr in results.items() if n == name and course in (None, c)
                  for r in rr]
            wait = sum(r.stats["scan_wait_s"] for r in rs)
            req = 100.0 * sum(s.request for s in all_s) / max(len(all_s), 1)
            lines.append(f"| {course or '**all**'} | {name} | {len(all_s)} | {len(nl)} | "
                         f"{share(nl, 'expected'):.1f} % | "
                         f"{share(nl, 'collision', 'stumble'):.1f} % | "
                         f"{share(nl, 'early'):.1f} % | {req:.1f} % | {wait:.0f} s |")
    lines += ["", "Upward steps (all courses) beside the paper's (IV):", "",
              "| | steps | as expected | collision (+ stumble) | early positive |",
              "|---|---|---|---|---|",
              f"| paper, LAURON III | - | {PAPER_UP[0]:.0f} % | {PAPER_UP[1]:.0f} % | "
              f"{PAPER_UP[2]:.0f} % |"]
    for name in policies:
        up = [s for s in steps(None, name) if s.kind == "up"]
        lines.append(f"| {name} | {len(up)} | {share(up, 'expected'):.1f} % | "
                     f"{share(up, 'collision', 'stumble'):.1f} % | {share(up, 'early'):.1f} % |")
    aig_nl = [s for s in steps(None, "aig") if s.kind != "level"]
    feet_nl = [s for s in steps(None, "feet") if s.kind != "level"]
    par = steps("parcours", "aig") if "parcours" in courses else steps(None, "aig")
    x = share(aig_nl, "expected")
    y = share(aig_nl, "collision", "stumble")
    z = x - share(feet_nl, "expected")
    w = 100.0 * sum(s.request for s in par) / max(len(par), 1)
    met = [("aig non-level as expected >= 95 %", x >= 95.0),
           ("collisions + stumbles <= 1 %", y <= 1.0),
           ("aig - feet >= 20 points", z >= 20.0),
           ("scan share (parcours) <= 30 %", w <= 30.0)]
    lines += ["", "Targets (issue 12): " + "; ".join(
        f"{t}: {'met' if ok else 'missed'}" for t, ok in met) + "."]
    last = (f"closed-loop: aig non-level expected {x:.1f} %, collisions {y:.1f} %, "
            f"aig-feet {z:.1f} points, scan share {w:.1f} %")
    return "\n".join(lines) + "\n", last


def write_section(text: str) -> None:
    """Replace (or append) the section of docs/metrics.md."""
    path = REPO / "docs" / "metrics.md"
    old = path.read_text(encoding="utf-8")
    pattern = re.compile(rf"^{re.escape(SECTION)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(old):
        new = pattern.sub(lambda _: text + "\n", old, count=1).rstrip("\n") + "\n"
    else:
        new = old.rstrip("\n") + "\n\n" + text
    path.write_text(new, encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--courses", default="stairs,blocks,parcours")
    ap.add_argument("--policies", default=",".join(POLICY_NAMES),
                    help="policies to walk (any of aigtool.sim.policies.POLICIES; the map "
                         "models too); the last line needs aig, and feet for its aig-feet")
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    courses = [c.strip() for c in a.courses.split(",") if c.strip()]
    policies = [p.strip() for p in a.policies.split(",") if p.strip()]
    results = run(courses, seeds, a.duration, policies)
    text, last = table(results, courses, seeds, a.duration, policies)
    print(text)
    if not a.no_write:
        write_section(text)
    print(last)


if __name__ == "__main__":
    main()
