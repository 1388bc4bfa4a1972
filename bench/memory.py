"""Benchmark: memory of the base map's blocks, per observed cell and as peak RSS.

Three parts:

1. **The sample walks** (the golden maps ``tests/golden/*.aig``, which are the builds of the
   sample logs): cells of the window, cells observed (``count > 0``), bytes per observed cell
   a dense ring would take (every cell of the window at its 15-byte record and 1-byte mark),
   and, for each block shape, the blocks that hold at least one observed cell at the end of
   the walk (blocks aligned to world cell indices, as the base map's are), their fill and the
   bytes per observed cell, counting 16 B per cell of every allocated block and 32 B per block
   (its link row; docs/storage.md). The base map's own figure (what the blocks in use take,
   the table included) comes from a replay of the same walk in part 3.
2. **Peak RSS of the grid alone**, each case in a fresh process (``VmHWM``): the interpreter
   with aigtool's grid imported (and its resident memory after each step: Python, numpy,
   numba, the grid's modules, the kernels loaded from numba's cache); the default window
   (8 x 8 x 2 m at 5 x 5 x 1 cm) after the pitched-lidar scene of ``bench/grid_vs_octomap.py``;
   a 20 x 20 x 2 m window at 5 x 5 x 1 cm filled with seeded rays until 5 % of its cells are
   observed. Each gives the blocks in use,
   the resident bytes of the store (``BaseMap.cell_nbytes``: the block table and the pool up
   to its high-water mark, the table of batch times) per observed cell, and the blocks'
   overhead (table, link rows and batch times against the 16 B of every allocated cell).
3. **Peak RSS of whole builds** (``aigtool build`` of the 2-minute sample, default window and
   a 20 m window), from ``getrusage`` of the child.

Usage::

    python bench/memory.py [--no-builds | --builds-only] [--blocks 2x2x4,4x4x4,8x8x8,16x16x8]
                           [--max-block 8x8x8]

Prints the tables (it writes nothing; docs/performance.md quotes them).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from common import peak_rss_bytes  # noqa: E402

BYTES_PER_CELL = 16  # aigtool.grid.budget.BYTES_PER_CELL (record + mark byte), checked in main()
BYTES_PER_BLOCK = 32  # a pool block's link row: six neighbours, its table index, a spare
SEED = 20240531


def load() -> str:
    """Return the 1-minute load average as text."""
    return f"{os.getloadavg()[0]:.2f}"


# ---------------------------------------------------------------- part 1: sample walks


def block_figures(observed: np.ndarray, origin: tuple[int, int, int],
                  block: tuple[int, int, int]) -> dict[str, float]:
    """Return allocated blocks, fill and bytes per observed cell for one block shape.

    `observed` is a window-order bool array whose element [0, 0, 0] is cell `origin`; blocks
    are aligned to world cell indices (block ``g // b`` per axis).
    """
    idx = np.nonzero(observed)
    keys = [((o + i) // b).astype(np.int64) for i, o, b in zip(idx, origin, block, strict=True)]
    packed = (keys[0] << 42) + ((keys[1] + (1 << 20)) << 21) + (keys[2] + (1 << 20))
    n_blocks = int(np.unique(packed).size)
    cells_per_block = block[0] * block[1] * block[2]
    n_obs = int(observed.sum())
    nbytes = n_blocks * (cells_per_block * BYTES_PER_CELL + BYTES_PER_BLOCK)
    return {"blocks": n_blocks, "fill": n_obs / max(1, n_blocks * cells_per_block),
            "bytes_per_observed": nbytes / max(1, n_obs), "nbytes": nbytes}


def sample_walks(blocks: list[tuple[int, int, int]]) -> list[str]:
    """Return the table rows of part 1."""
    from aigtool.report.files import load_map

    rows = ["| walk | window cells | observed | dense B per observed cell | "
            + " | ".join(f"{'x'.join(map(str, b))}: blocks, fill, B per observed" for b in blocks)
            + " |", "|---|---|---|---|" + "---|" * len(blocks)]
    for name in ("parcours", "outdoor"):
        layers, meta = load_map(REPO / "tests" / "golden" / f"{name}.aig")
        observed = layers["base/count"] > 0
        origin = tuple(int(v) for v in meta["base"]["origin_index"])
        n_obs = int(observed.sum())
        dense = observed.size * BYTES_PER_CELL / max(1, n_obs)
        cols = []
        for b in blocks:
            f = block_figures(observed, origin, b)  # type: ignore[arg-type]
            cols.append(f"{f['blocks']:,}, {100 * f['fill']:.1f} %, "
                        f"{f['bytes_per_observed']:.1f} B")
        rows.append(f"| {name} ({tuple(observed.shape)}) | {observed.size:,} | {n_obs:,} "
                    f"({100 * n_obs / observed.size:.1f} %) | {dense:.1f} B | "
                    + " | ".join(cols) + " |")
    return rows


# ---------------------------------------------------------------- part 2: the grid alone


def rss_bytes() -> int:
    """Return this process's resident set size now, in bytes (Linux ``VmRSS``)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    return 0


def case_imports() -> dict[str, Any]:
    """Return the peak RSS of the interpreter with the grid and its kernels loaded, and the
    resident memory after each step of getting there."""
    import dataclasses

    steps = [("python with numpy", rss_bytes())]
    import numba  # noqa: F401

    steps.append(("+ import numba", rss_bytes()))
    from aigtool.config import Config
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.integrate import Integrator, integrate_rays
    from aigtool.rules import gain_table, load_rules

    steps.append(("+ aigtool's grid modules, rules", rss_bytes()))
    small = dataclasses.replace(Config().grid, size_xy_m=1.0, height_span_m=0.5,
                                height_below_m=0.3)
    bmap = BaseMap(small)
    bmap.move_to((1000.0, 0.0, 0.0))
    steps.append(("+ a small map scrolled (clear_box, elevation kernels)", rss_bytes()))
    model = Integrator(gain_table(load_rules(None), [0.8, 0.5, 0.95, 0.7]))
    steps.append(("+ the gain table", rss_bytes()))
    integrate_rays(bmap, model, [[1000.0, 0.0, 0.2]], [[1000.1, 0.0, 0.0]], kind=0, t_ns=1,
                   motion=0.0)
    steps.append(("+ one batch (the update kernel)", rss_bytes()))
    return {"peak_rss": peak_rss_bytes(), "steps": steps}


def _integrate(bmap: Any, model: Any, origins: list[np.ndarray], ends: list[np.ndarray]
               ) -> float:
    from aigtool.grid.integrate import integrate_rays

    t0 = time.process_time()
    for k, (o, e) in enumerate(zip(origins, ends, strict=True)):
        bmap.move_to(o)
        integrate_rays(bmap, model, o, e, kind=3, t_ns=(k + 1) * 100_000_000, motion=0.2)
    return time.process_time() - t0


def case_window(size_xy_m: float, target_observed: float | None) -> dict[str, Any]:
    """Return peak RSS and observed cells of one window after seeded rays (see the docstring)."""
    import dataclasses

    from grid_vs_octomap import gains_for, make_pitched_scans

    from aigtool.config import Config
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.integrate import Integrator

    cfg = Config()
    grid = dataclasses.replace(cfg.grid, size_xy_m=size_xy_m)
    if os.environ.get("AIGTOOL_BENCH_MAX_BLOCK"):
        from aigtool.grid import blocks

        blocks.MAX_BLOCK = tuple(int(v) for v in os.environ["AIGTOOL_BENCH_MAX_BLOCK"].split("x"))
    model = Integrator(gains_for(cfg))
    rng = np.random.default_rng(SEED)
    if target_observed is None:
        origins, ends = make_pitched_scans(200, 1000)
        bmap = BaseMap(grid, center_m=origins[0])
        cpu = _integrate(bmap, model, origins, ends)
    else:
        # A fixed sensor mast 1 m up at seeded places of the window, rays to the ground
        # within 4 m: batches of 2,000 rays until the observed share reaches the target.
        bmap = BaseMap(grid, center_m=(0.0, 0.0, 1.0))
        (x0, x1), (y0, y1), _ = bmap.bounds_m()
        cpu = 0.0
        observed = 0.0
        while observed < target_observed:
            o = np.array([rng.uniform(x0 + 1, x1 - 1), rng.uniform(y0 + 1, y1 - 1), 1.0])
            r = rng.uniform(0.5, 4.0, 2000)
            a = rng.uniform(-np.pi, np.pi, 2000)
            e = np.c_[o[0] + r * np.cos(a), o[1] + r * np.sin(a),
                      rng.normal(0.0, 0.02, 2000)]
            e[:, 0] = np.clip(e[:, 0], x0 + 1e-3, x1 - 1e-3)
            e[:, 1] = np.clip(e[:, 1], y0 + 1e-3, y1 - 1e-3)
            t0 = time.process_time()
            from aigtool.grid.integrate import integrate_rays

            integrate_rays(bmap, model, o, e, kind=3, t_ns=1, motion=0.0)
            cpu += time.process_time() - t0
            observed = bmap.blocks.observed_cells() / bmap.n_cells
    st = bmap.blocks
    n_obs = st.observed_cells()
    return {"shape": list(bmap.shape), "cells": bmap.n_cells, "observed": n_obs,
            "peak_rss": peak_rss_bytes(), "cpu_s": cpu, "array_bytes": bmap.cell_nbytes(),
            "block": list(st.block), "blocks": st.blocks_in_use, "high_water": st.high_water,
            "cell_bytes": (st.high_water + 1) * st.block_cells * BYTES_PER_CELL,
            "overhead_bytes": (st.table.nbytes + (st.high_water + 1) * BYTES_PER_BLOCK
                               + st.times_nbytes())}


def child(case: str) -> None:
    """Run one case of part 2 and print its JSON (the child process of :func:`run_case`)."""
    if case == "imports":
        out = case_imports()
    elif case == "default":
        out = case_window(8.0, None)
    else:
        out = case_window(20.0, 0.05)
    print(json.dumps(out))


def run_case(case: str) -> dict[str, Any]:
    """Return the JSON figures of `case`, run in a fresh interpreter."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    res = subprocess.run([sys.executable, __file__, "--child", case], capture_output=True,
                         text=True, env=env, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------- part 3: whole builds


def build_peak(size_xy_m: float | None) -> dict[str, Any]:
    """Return the peak RSS and wall time of ``aigtool build`` of the 2-minute sample."""
    log = REPO / "sample_logs" / "parcours" / "parcours.mcap"
    with tempfile.TemporaryDirectory(prefix="aigtool-mem-") as tmp:
        args = [sys.executable, "-m", "aigtool", "build", str(log), "-o", f"{tmp}/out",
                "--quiet"]
        if size_xy_m is not None:
            cfg = Path(tmp) / "grid.toml"
            cfg.write_text(f"[grid]\nsize_xy_m = {size_xy_m}\n")
            args += ["--config", str(cfg)]
        env = dict(os.environ, PYTHONPATH=str(REPO))
        # ru_maxrss of RUSAGE_CHILDREN is the largest child so far, so the build runs under
        # a fresh interpreter (this file with --build-child) that has no other child.
        res = subprocess.run([sys.executable, __file__, "--build-child", json.dumps(args)],
                             check=True, env=env, cwd=tmp, capture_output=True, text=True)
        return json.loads(res.stdout.strip().splitlines()[-1])


def build_child(args_json: str) -> None:
    """Run one build (the argv in `args_json`) and print its peak RSS and wall time as JSON."""
    t0 = time.perf_counter()
    subprocess.run(json.loads(args_json), check=True)
    wall = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    print(json.dumps({"peak_rss": peak, "wall_s": wall}))


def mib(n: float) -> str:
    """Return `n` bytes in MiB, one decimal."""
    return f"{n / 2**20:,.1f} MiB"


def main() -> None:
    """Run the three parts and print their tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", default="2x2x4,4x4x4,8x8x8,16x16x8,16x16x16",
                    help="block shapes (cells x, y, z) for the block-sparse figures")
    ap.add_argument("--max-block", default="",
                    help="the base map's largest block (cells x, y, z) in parts 2 and 3 "
                         "(default aigtool.grid.blocks.MAX_BLOCK)")
    ap.add_argument("--no-builds", action="store_true", help="skip part 3")
    ap.add_argument("--builds-only", action="store_true", help="only part 3")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--build-child", help=argparse.SUPPRESS)
    ns = ap.parse_args()
    if ns.build_child:
        build_child(ns.build_child)
        return
    if ns.child:
        child(ns.child)
        return
    from aigtool.grid.budget import BYTES_PER_CELL as store_bytes

    assert store_bytes == BYTES_PER_CELL, "bench/memory.py's BYTES_PER_CELL is stale"
    blocks = [tuple(int(v) for v in b.split("x")) for b in ns.blocks.split(",")]
    if ns.max_block:
        os.environ["AIGTOOL_BENCH_MAX_BLOCK"] = ns.max_block
    print(f"load average (1 min) at the start: {load()}\n")
    if not ns.builds_only:
        grid_alone(blocks)
    if not ns.no_builds:
        print("\nWhole builds of the 2-minute sample (parcours.mcap), peak RSS of the process:\n")
        print("| window | peak RSS | wall |")
        print("|---|---|---|")
        for size in (None, 20.0):
            r = build_peak(size)
            print(f"| {'default 8 m' if size is None else f'{size:g} m'} | "
                  f"{mib(r['peak_rss'])} | "
                  f"{r['wall_s']:.1f} s |")
    print(f"\nload average (1 min) at the end: {load()}")


def grid_alone(blocks: list[tuple[int, ...]]) -> None:
    """Print the tables of parts 1 and 2."""
    print(f"Sample walks (golden maps, end of the walk), {BYTES_PER_CELL} B per cell, "
          f"{BYTES_PER_BLOCK} B per block:\n")
    print("\n".join(sample_walks(blocks)))  # type: ignore[arg-type]
    print("\nThe grid alone, each in a fresh process (peak RSS = VmHWM):\n")
    print("| case | window | cells | observed | blocks in use (high water), shape | store "
          "(table + pool) | B per observed cell | block overhead | peak RSS | CPU of the "
          "inserts |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    base = run_case("imports")
    print(f"| interpreter + grid kernels | - | - | - | - | - | - | - | {mib(base['peak_rss'])} "
          f"| - |")
    steps = "; ".join(f"{label} {mib(v)}" for label, v in base["steps"])
    print(f"\n(resident after each step of the first row: {steps})\n")
    for case, label in (("default", "pitched lidar, default window 8 x 8 x 2 m"),
                        ("wide", "20 x 20 x 2 m at 5 x 5 x 1 cm, 5 % observed")):
        r = run_case(case)
        print(f"| {label} | {tuple(r['shape'])} | {r['cells']:,} | {r['observed']:,} "
              f"({100 * r['observed'] / r['cells']:.1f} %) | {r['blocks']:,} "
              f"({r['high_water']:,}), {'x'.join(map(str, r['block']))} | "
              f"{mib(r['array_bytes'])} | {r['array_bytes'] / max(1, r['observed']):.1f} B | "
              f"{100 * r['overhead_bytes'] / r['cell_bytes']:.1f} % | {mib(r['peak_rss'])} | "
              f"{r['cpu_s']:.2f} s |")


if __name__ == "__main__":
    main()
