"""Benchmark: whole-process time of the light commands (`--version`, `--help`, `info`).

Each command runs as a fresh process through the ``aigtool`` console script of this Python
(not a pyenv shim, which adds its own ~0.1 s), as a user runs it; wall time and CPU time (user
+ system) per run, the machine's load beside them. The package is byte-compiled first
(``compileall``), as an installed package is.

Usage::

    python bench/startup.py [--repeats 3] [--base OTHER_CHECKOUT] [--only info]

The commands run this checkout's package (``PYTHONPATH`` set to it, whatever is installed);
``--base`` times another checkout of the repository too (byte-compiled as well), each command
alternately in this one and in that one, for an A/B on a loaded machine.

Targets (docs/performance.md, "Whole-process targets"): ``aigtool --version`` at most 0.25 s,
``aigtool info`` on a sample log at most 0.6 s, whole process (``info --no-predict`` is timed
too: the one pass over the log without the dry run of the pipeline); neither ``--version`` nor
``--help`` imports numpy (tests/test_startup.py checks that part).
"""

from __future__ import annotations

import argparse
import compileall
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

from common import REPO

SAMPLES = ("parcours/parcours.mcap", "parcours/parcours_ros2", "parcours/parcours.bag",
           "parcours/parcours.serial")


def run(cmd: list[str], package: Path = REPO) -> tuple[float, float]:
    """Return the wall and CPU time (user + system, children included) of one process.

    The process imports aigtool from the checkout `package`.
    """
    env = dict(os.environ, PYTHONPATH=str(package))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=REPO, env=env)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def main() -> None:
    """Print wall and CPU time of each light command, per run, with the load average."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--base", type=Path, default=None,
                    help="another checkout to time alternately with this one (A/B)")
    ap.add_argument("--only", default="", help="time only the commands containing this text")
    args = ap.parse_args()
    packages = [("this", REPO)] + ([("base", args.base.resolve())] if args.base else [])
    for _, package in packages:
        compileall.compile_dir(str(package / "aigtool"), quiet=1)
    script = Path(sys.executable).with_name("aigtool")
    base = [str(script)] if script.exists() else [sys.executable, "-m", "aigtool"]
    if shutil.which("aigtool") is None:
        print("note: no aigtool on PATH; running", " ".join(base))
    cases = [("python -c pass", [sys.executable, "-c", "pass"]),
             ("aigtool --version", [*base, "--version"]),
             ("aigtool --help", [*base, "--help"])]
    cases += [(f"aigtool info {s}", [*base, "info", str(REPO / "sample_logs" / s)])
              for s in SAMPLES]
    # what the log holds alone: the one pass over the log, no dry run of the pipeline (and no
    # numba, which the pipeline's modules import)
    cases += [(f"aigtool info --no-predict {SAMPLES[0]}",
               [*base, "info", "--no-predict", str(REPO / "sample_logs" / SAMPLES[0])])]
    print("| command | checkout | run | wall | CPU | load |\n|---|---|---|---|---|---|")
    for label, cmd in cases:
        if args.only not in label:
            continue
        for i in range(args.repeats):
            for name, package in packages:
                wall, cpu = run(cmd, package)
                print(f"| `{label}` | {name} | {i + 1} | {wall:.3f} s | {cpu:.3f} s | "
                      f"{os.getloadavg()[0]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
