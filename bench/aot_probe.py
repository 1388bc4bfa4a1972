"""Probe: a build with ahead-of-time compiled kernels (``numba.pycc``) against numba's JIT.

Not a part of aigtool: it measures what compiling a build's kernels ahead of time would give
(docs/performance.md, "Whole-process targets"). Steps, each in a fresh process:

1. a JIT build of the log, which records the signature of every kernel the build calls from
   Python (taken from numba's dispatchers afterwards);
2. ``numba.pycc`` compiles those kernels from the same Python functions with those signatures
   into one extension module (gcc; minutes);
3. a build with the module's functions in place of the dispatchers, and a JIT build, alternately
   ``--repeats`` times: CPU time of each (the picture worker included), whether numba was
   imported, and whether the two builds' outputs are the same bytes (``timing.json`` aside).

Usage::

    python bench/aot_probe.py [LOG] [--repeats 3] [--work DIR]
"""

from __future__ import annotations

import argparse
import filecmp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import REPO

KERNELS = {"attitude": ("aigtool.robot.attitude", "_attitude_kernel"),
           "leg_odometry": ("aigtool.robot.pose", "_leg_odometry_kernel"),
           "many": ("aigtool.grid.integrate", "_many_kernel"),
           "elevation": ("aigtool.grid.elevation", "_elevation_kernel"),
           "clear_box": ("aigtool.grid.blocks", "clear_box"),
           "unroll": ("aigtool.grid.blocks", "_unroll")}

_COMPILE = """
import importlib, sys
from aigtool.cli import main
try:
    main(["build", sys.argv[1], "-o", sys.argv[2] + "/sig", "--force", "--quiet"])
except SystemExit:
    pass
from numba.pycc import CC
cc = CC("aig_aot_probe")
cc.output_dir = sys.argv[2]
for name, (module, attr) in {kernels!r}.items():
    d = getattr(importlib.import_module(module), attr)
    d = d.dispatcher() if hasattr(d, "dispatcher") else d
    for i, cres in enumerate(d.overloads.values()):
        cc.export(f"{{name}}_{{i}}", cres.signature)(d.py_func)
cc.compile()
"""

_BUILD = """
import importlib, sys
if sys.argv[3] == "aot":
    sys.path.insert(0, sys.argv[2])
    import aig_aot_probe as aot
    for name, (module, attr) in {kernels!r}.items():
        setattr(importlib.import_module(module), attr, getattr(aot, name + "_0"))
    import aigtool.build
    aigtool.build.grid_kernels_cold = lambda: False  # it looks at the dispatchers' caches
from aigtool.cli import main
try:
    main(["build", sys.argv[1], "-o", sys.argv[2] + "/" + sys.argv[3], "--force", "--quiet"])
except SystemExit as exc:
    if exc.code:
        raise
print("numba imported:", "numba" in sys.modules)
"""


def run(code: str, *args: str) -> tuple[float, float, str]:
    """Return wall time, CPU time (children included) and the output of one process."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code, *args], check=True, capture_output=True,
                         text=True, cwd=REPO, env=env).stdout
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return time.perf_counter() - t0, cpu, out.strip()


def same_outputs(a: Path, b: Path) -> bool:
    """Return whether two build directories hold the same bytes (``timing.json`` aside)."""
    names = sorted(p.name for p in a.iterdir() if p.name != "timing.json")
    return names == sorted(p.name for p in b.iterdir() if p.name != "timing.json") and all(
        filecmp.cmp(a / n, b / n, shallow=False) for n in names)


def main() -> None:
    """Print the AOT module's build time and the two kinds of build, alternately, with the load."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log", nargs="?", default=str(REPO / "sample_logs/parcours/parcours.mcap"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--work", type=Path, default=None, help="folder for the module and builds")
    args = ap.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="aigtool-aot-"))
    work.mkdir(parents=True, exist_ok=True)
    log = str(Path(args.log).resolve())
    if not list(work.glob("aig_aot_probe*.so")):
        wall, cpu, _ = run(_COMPILE.format(kernels=KERNELS), log, str(work))
        print(f"AOT module of {len(KERNELS)} kernels: {wall:.1f} s wall, {cpu:.1f} s CPU "
              f"(with one JIT build), load {os.getloadavg()[0]:.1f}")
    print("| build | run | wall | CPU | numba imported | load |\n|---|---|---|---|---|---|")
    for i in range(args.repeats):
        for kind in ("aot", "jit"):
            wall, cpu, out = run(_BUILD.format(kernels=KERNELS), log, str(work), kind)
            print(f"| {kind} | {i + 1} | {wall:.2f} s | {cpu:.2f} s | "
                  f"{out.endswith('True')} | {os.getloadavg()[0]:.1f} |", flush=True)
    print("outputs byte-identical:", same_outputs(work / "aot", work / "jit"))


if __name__ == "__main__":
    main()
