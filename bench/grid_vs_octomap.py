"""Benchmark: AIG base-map insertion against OctoMap on one seeded ray set.

Two scenes (seeded generators, every ray a hit):

* ``long``: a ground plane z = 0 with six boxes; a sensor 1 m above the ground moves 5 cm along
  x per scan; 200 scans of 1,000 rays with ranges 0.6-4 m in every direction below the
  horizon;
* ``pitched``: a 2D lidar as a walking robot carries one: 1,000 beams over 270 deg in one plane,
  pitched 30 deg down, 0.6 m above the floor of a corridor 2.5 m wide and 1.6 m high with the
  same six boxes, the base moving 2.5 cm per scan and rocking +-3 deg in pitch and roll; rays
  mostly 1-2 m (floor ahead, walls beside, ceiling behind).

The same rays of a scene go, in one run, into

(a) OctoMap (``pyoctomap.OcTree(0.05)``, ``insertPointCloud(..., lazy_eval=True)`` per scan and
    ``updateInnerOccupancy()`` at the end),
(b) the AIG with 5 cm cubes (``resolution_z_m = 0.05``),
(c) the AIG at the paper's 5 x 5 x 1 cm,

with fuzzy gains, neighbourhood term and meta information (the full update), after a warm-up
that compiles (or loads) the numba kernels; CPU time, best of 3 runs. The AIG windows scroll
with the sensor (``move_to`` before every scan); its rate is given with and without it.
It also gives the memory of the AIG's blocks at the end of each scene (bytes of the block
table and the blocks in use per observed cell).

Usage::

    python bench/grid_vs_octomap.py [--scene long|pitched|all] [--scans 200] [--rays 1000]
                                    [--repeats 3] [--threads N] [--no-baselines] [--no-write]

With ``--threads`` above 1 (default 2) the AIG rows are also run on that many threads, rated by
wall-clock time against OctoMap's wall clock.

Prints the figures and rewrites the section "## Grid insertion vs OctoMap" of
docs/performance.md (other sections are kept).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import sys
import time
from pathlib import Path
from typing import Any

import numba
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "bench"))

from common import machine, write_section  # noqa: E402

from aigtool.config import Config  # noqa: E402
from aigtool.grid import fuzzy  # noqa: E402
from aigtool.grid.basemap import BaseMap  # noqa: E402
from aigtool.grid.integrate import Integrator, integrate_rays  # noqa: E402
from aigtool.grid.models import BASELINES, make_baseline  # noqa: E402

SECTION = "## Grid insertion vs OctoMap"
SEED = 20240531
STEP_M = 0.05
HEIGHT_M = 1.0
RANGE_MIN_M, RANGE_MAX_M = 0.6, 4.0


def make_boxes(rng: np.random.Generator, n: int = 6) -> np.ndarray:
    """Return (n, 2, 3) axis-aligned boxes (lower, upper corner) standing on the ground."""
    boxes = np.empty((n, 2, 3))
    for i in range(n):
        cx = 1.0 + i * 1.6 + rng.uniform(-0.3, 0.3)
        cy = rng.uniform(-1.5, 1.5)
        hx, hy = rng.uniform(0.15, 0.4, size=2)
        h = rng.uniform(0.1, 0.6)
        boxes[i, 0] = (cx - hx, cy - hy, 0.0)
        boxes[i, 1] = (cx + hx, cy + hy, h)
    return boxes


def first_hit(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Return the range of the first hit of each unit ray (ground or box); inf if none."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
        best = t_ground
        inv = 1.0 / dirs
        for lo, hi in boxes:
            ta = (lo - origin) * inv
            tb = (hi - origin) * inv
            t0 = np.nanmax(np.minimum(ta, tb), axis=1)
            t1 = np.nanmin(np.maximum(ta, tb), axis=1)
            hit = (t1 >= t0) & (t1 > 0) & (t0 > 0)
            best = np.where(hit & (t0 < best), t0, best)
    return best


def make_scans(n_scans: int, n_rays: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Return per scan the sensor origin (3,) and the hit points (n_rays, 3), seeded."""
    rng = np.random.default_rng(SEED)
    boxes = make_boxes(rng)
    origins, ends = [], []
    for k in range(n_scans):
        o = np.array([k * STEP_M, 0.0, HEIGHT_M])
        pts: list[np.ndarray] = []
        have = 0
        while have < n_rays:
            m = 2 * n_rays
            az = rng.uniform(-np.pi, np.pi, m)
            # Depression angles whose ground range lies in [0.6, 4] m (boxes may shorten it).
            dep = rng.uniform(np.arcsin(HEIGHT_M / RANGE_MAX_M), np.pi / 2, m)
            d = np.c_[np.cos(dep) * np.cos(az), np.cos(dep) * np.sin(az), -np.sin(dep)]
            r = first_hit(o, d, boxes)
            ok = (r >= RANGE_MIN_M) & (r <= RANGE_MAX_M)
            p = o + d[ok] * r[ok, None]
            pts.append(p)
            have += len(p)
        origins.append(o)
        ends.append(np.concatenate(pts)[:n_rays])
    return origins, ends


PITCH_RAD = np.radians(30.0)
LIDAR_HEIGHT_M = 0.6
CORRIDOR_HALF_WIDTH_M, CEILING_M = 1.25, 1.6
PITCHED_STEP_M = 0.025
FOV_RAD = np.radians(270.0)


def _rot(roll: float, pitch: float) -> np.ndarray:
    """Return the rotation R_x(roll) @ R_y(pitch)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return rx @ ry


def corridor_hit(origin: np.ndarray, dirs: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Return the range of the first hit of each unit ray: floor, boxes, walls or ceiling."""
    best = first_hit(origin, dirs, boxes)
    with np.errstate(divide="ignore", invalid="ignore"):
        for t in (np.where(dirs[:, 1] > 0, (CORRIDOR_HALF_WIDTH_M - origin[1]) / dirs[:, 1],
                           np.inf),
                  np.where(dirs[:, 1] < 0, (-CORRIDOR_HALF_WIDTH_M - origin[1]) / dirs[:, 1],
                           np.inf),
                  np.where(dirs[:, 2] > 0, (CEILING_M - origin[2]) / dirs[:, 2], np.inf)):
            best = np.minimum(best, t)
    return best


def make_pitched_scans(n_scans: int, n_beams: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Return per scan the lidar origin (3,) and its beams' hit points (n_beams, 3), seeded.

    A planar scan of `n_beams` beams evenly over 270 deg, the plane pitched 30 deg down, on a
    base that moves along the corridor and rocks as a walking body does.
    """
    rng = np.random.default_rng(SEED)
    boxes = make_boxes(rng)
    boxes[:, :, 1] = np.clip(boxes[:, :, 1], -CORRIDOR_HALF_WIDTH_M, CORRIDOR_HALF_WIDTH_M)
    az = np.linspace(-FOV_RAD / 2, FOV_RAD / 2, n_beams)
    beam = np.c_[np.cos(az), np.sin(az), np.zeros(n_beams)]  # in the scan plane
    origins, ends = [], []
    for k in range(n_scans):
        phase = 2 * np.pi * k / 20.0  # one gait cycle every 20 scans
        rot = _rot(np.radians(3.0) * np.sin(phase), PITCH_RAD + np.radians(3.0) * np.cos(phase))
        o = np.array([k * PITCHED_STEP_M, 0.05 * np.sin(phase / 2),
                      LIDAR_HEIGHT_M + 0.02 * np.sin(2 * phase)])
        d = beam @ rot.T
        r = corridor_hit(o, d, boxes)
        r = r + rng.normal(0.0, 0.005, n_beams)  # range noise, 5 mm
        origins.append(o)
        ends.append(o + d * r[:, None])
    return origins, ends


SCENES = {"long": make_scans, "pitched": make_pitched_scans}


def gains_for(cfg: Config) -> fuzzy.GainTable:
    """Return the gain table of the shipped rules for the configured sensor qualities."""
    text = (REPO / "aigtool" / "grid" / "rules" / "default.rules").read_text(encoding="utf-8")
    rules = fuzzy.parse_rules(text, "default.rules")
    s = cfg.sensors
    return fuzzy.compile_gain_table(rules, [s.laser.quality, s.ir.quality, s.foot.quality,
                                            s.scanner.quality])


def run_aig(cfg: Config, gains: fuzzy.GainTable, resolution_z_m: float,
            origins: list[np.ndarray], ends: list[np.ndarray], repeats: int,
            make_model: Any = None, threads: int = 1) -> dict[str, Any]:
    """Insert every scan into a fresh base map; return the best of `repeats` runs.

    `make_model` makes the cell model (default the AIG, ``Integrator(gains, threads)``; a
    baseline of ``aigtool.grid.models`` for its row). Rates of process CPU time and, for
    threads, of wall-clock time (``rays_per_s_wall``).
    """
    if make_model is None:
        def make_model() -> Any:
            return Integrator(gains, threads=threads)
    grid = dataclasses.replace(cfg.grid, resolution_z_m=resolution_z_m)
    # Warm-up on a throw-away map: loads or compiles every kernel used below.
    model = make_model()
    warm = BaseMap(grid, center_m=origins[0])
    integrate_rays(warm, model, origins[0], ends[0], kind=fuzzy.SENSOR_SCANNER, t_ns=1,
                   motion=0.2)
    warm.move_to(origins[1])
    del warm
    best: dict[str, Any] = {}
    for _ in range(repeats):
        bmap = BaseMap(grid, center_m=origins[0])
        model = make_model()
        t_ins = t_move = t_wall = 0.0
        cells = 0
        for k, (o, e) in enumerate(zip(origins, ends, strict=True)):
            t0 = time.process_time()
            bmap.move_to(o)
            t1 = time.process_time()
            w1 = time.perf_counter()
            st = integrate_rays(bmap, model, o, e, kind=fuzzy.SENSOR_SCANNER,
                                t_ns=(k + 1) * 100_000_000, motion=0.2)
            t_wall += time.perf_counter() - w1
            t2 = time.process_time()
            t_move += t1 - t0
            t_ins += t2 - t1
            cells += st.cells_updated
        n_rays = sum(len(e) for e in ends)
        run = {"rays_per_s": n_rays / t_ins, "rays_per_s_with_scroll": n_rays / (t_ins + t_move),
               "rays_per_s_wall": n_rays / t_wall,
               "insert_s": t_ins, "move_s": t_move, "cells_per_scan": cells / len(ends),
               "shape": bmap.shape, "cell_bytes": bmap.cell_nbytes(),
               "observed": bmap.blocks.observed_cells(), "blocks": bmap.blocks.blocks_in_use,
               "block": bmap.blocks.block, "threads": threads}
        key = "rays_per_s" if threads == 1 else "rays_per_s_wall"
        if not best or run[key] > best[key]:
            best = run
    return best


def run_octomap(origins: list[np.ndarray], ends: list[np.ndarray], repeats: int
                ) -> dict[str, Any]:
    """Insert every scan into a fresh OcTree(0.05); return the best of `repeats` runs."""
    import pyoctomap

    warm = pyoctomap.OcTree(0.05)
    warm.insertPointCloud(ends[0], origins[0], max_range=-1.0, lazy_eval=True)
    best: dict[str, Any] = {}
    for _ in range(repeats):
        tree = pyoctomap.OcTree(0.05)
        w0 = time.perf_counter()
        t0 = time.process_time()
        for o, e in zip(origins, ends, strict=True):
            tree.insertPointCloud(e, o, max_range=-1.0, lazy_eval=True)
        t1 = time.process_time()
        tree.updateInnerOccupancy()
        t2 = time.process_time()
        w2 = time.perf_counter()
        n_rays = sum(len(e) for e in ends)
        run = {"rays_per_s": n_rays / (t2 - t0), "insert_s": t1 - t0, "inner_s": t2 - t1,
               "leaves": tree.getNumLeafNodes(), "rays_per_s_wall": n_rays / (w2 - w0)}
        if not best or run["rays_per_s"] > best["rays_per_s"]:
            best = run
    return best


@numba.njit
def _gain_loop(args, kinds, motion, neigh, count, age_ms, n_sensors):  # type: ignore[no-untyped-def]
    acc = 0.0
    for i in range(neigh.shape[0]):
        k_cred, k_in = fuzzy.k_gains(args, kinds[i], motion[i], neigh[i], count[i], age_ms[i],
                                     n_sensors[i])
        acc += k_cred + k_in
    return acc


@numba.njit
def _batch_gain_loop(args, kind, motion, neigh, count, age_ms, n_sensors):  # type: ignore[no-untyped-def]
    # The grid's way inside one batch: the batch constants once, then k_gains_batch per cell.
    acc = 0.0
    prep = fuzzy.gains_prep(args, kind, motion)
    for i in range(neigh.shape[0]):
        k_cred, k_in = fuzzy.k_gains_batch(args, prep, kind, motion, neigh[i], count[i],
                                           age_ms[i], n_sensors[i])
        acc += k_cred + k_in
    return acc


def gains_ns_per_call(gains: fuzzy.GainTable, n: int = 200_000) -> tuple[float, float]:
    """Return the CPU ns per ``k_gains`` and per ``k_gains_batch`` call (random inputs, best of 3).

    The two loops alternate, so that a change of the machine's load hits both alike.
    """
    rng = np.random.default_rng(SEED)
    kinds = np.full(n, fuzzy.SENSOR_SCANNER, dtype=np.int64)
    motion = np.full(n, 0.2)
    rest = (rng.uniform(0, 1, n), rng.integers(0, 12, n), rng.uniform(0, 2000, n),
            rng.integers(0, 3, n))
    _gain_loop(gains.kernel_args, kinds[:10], motion[:10], *(a[:10] for a in rest))
    _batch_gain_loop(gains.kernel_args, fuzzy.SENSOR_SCANNER, 0.2, *(a[:10] for a in rest))
    best_one = best_batch = np.inf
    for _ in range(3):
        t0 = time.process_time()
        _gain_loop(gains.kernel_args, kinds, motion, *rest)
        t1 = time.process_time()
        _batch_gain_loop(gains.kernel_args, fuzzy.SENSOR_SCANNER, 0.2, *rest)
        t2 = time.process_time()
        best_one, best_batch = min(best_one, t1 - t0), min(best_batch, t2 - t1)
    return best_one / n * 1e9, best_batch / n * 1e9


def load() -> str:
    """Return the machine's load averages (1, 5, 15 minutes) as a short string."""
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f}, {five:.2f}, {fifteen:.2f}"


def run_scene(name: str, cfg: Config, gains: fuzzy.GainTable, ns: argparse.Namespace,
              baselines: bool) -> dict[str, Any]:
    """Return the figures of one scene: OctoMap, the AIG at 5 cm and 5 x 5 x 1 cm, baselines."""
    origins, ends = SCENES[name](ns.scans, ns.rays)
    lengths = np.concatenate([np.linalg.norm(e - o, axis=1) for o, e in zip(origins, ends,
                                                                              strict=True)])
    out: dict[str, Any] = {"name": name, "p5_p95_m": np.percentile(lengths, [5, 95]),
                           "load_before": load()}
    out["octo"] = run_octomap(origins, ends, ns.repeats)
    out["aig5"] = run_aig(cfg, gains, 0.05, origins, ends, ns.repeats)
    out["aig1"] = run_aig(cfg, gains, 0.01, origins, ends, ns.repeats)
    if ns.threads > 1:
        out["aig5_t"] = run_aig(cfg, gains, 0.05, origins, ends, ns.repeats, threads=ns.threads)
        out["aig1_t"] = run_aig(cfg, gains, 0.01, origins, ends, ns.repeats, threads=ns.threads)
    out["baselines"] = {} if not baselines else {
        b: run_aig(cfg, gains, 0.05, origins, ends, ns.repeats, lambda b=b: make_baseline(b))
        for b in BASELINES}
    out["load_after"] = load()
    return out


def scene_rows(sc: dict[str, Any]) -> list[str]:
    """Return the table rows of one scene (the ratio column is against its OctoMap row)."""
    octo, aig5, aig1 = sc["octo"], sc["aig5"], sc["aig1"]
    name = sc["name"]
    rows = [
        f"| {name} | (a) OctoMap `OcTree(0.05)` | 5 cm cubes | {octo['rays_per_s']:,.0f} | "
        f"1.00 | insertPointCloud lazy_eval, updateInnerOccupancy {octo['inner_s'] * 1e3:.0f} "
        f"ms included; {octo['leaves']:,} leaves |",
        f"| {name} | (b) AIG | 5 cm cubes {aig5['shape']} | {aig5['rays_per_s']:,.0f} | "
        f"{aig5['rays_per_s'] / octo['rays_per_s']:.2f} | {aig5['cells_per_scan']:,.0f} cells "
        f"updated per scan; with scrolling {aig5['rays_per_s_with_scroll']:,.0f} rays/s |",
        f"| {name} | (c) AIG | 5 x 5 x 1 cm {aig1['shape']} | {aig1['rays_per_s']:,.0f} | "
        f"{aig1['rays_per_s'] / octo['rays_per_s']:.2f} | {aig1['cells_per_scan']:,.0f} cells "
        f"updated per scan; with scrolling {aig1['rays_per_s_with_scroll']:,.0f} rays/s |"]
    for key, label, cells in (("aig5_t", "(b')", "5 cm cubes"), ("aig1_t", "(c')", "5 x 5 x 1 cm")):
        if key in sc:
            r = sc[key]
            rows.append(
                f"| {name} | {label} AIG, {r['threads']} threads, wall clock | {cells} | "
                f"{r['rays_per_s_wall']:,.0f} | "
                f"{r['rays_per_s_wall'] / octo['rays_per_s_wall']:.2f} | against OctoMap's "
                f"wall-clock {octo['rays_per_s_wall']:,.0f} rays/s; one thread, wall clock: "
                f"{sc[key[:-2]]['rays_per_s_wall']:,.0f} |")
    for i, (b, r) in enumerate(sc["baselines"].items()):
        rows.append(f"| {name} | ({chr(ord('d') + i)}) `{b}` baseline | 5 cm cubes | "
                    f"{r['rays_per_s']:,.0f} | {r['rays_per_s'] / octo['rays_per_s']:.2f} | "
                    f"the same rays and DDA (docs/models.md); with scrolling "
                    f"{r['rays_per_s_with_scroll']:,.0f} rays/s |")
    return rows


def main() -> None:
    """Run the benchmark, print the figures and update docs/performance.md."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", choices=[*SCENES, "all"], default="all")
    ap.add_argument("--scans", type=int, default=200)
    ap.add_argument("--rays", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3, help="runs per map; the best counts")
    ap.add_argument("--no-baselines", action="store_true", help="skip the baseline models' rows")
    ap.add_argument("--no-write", action="store_true", help="only print")
    ap.add_argument("--threads", type=int, default=2,
                    help="also run the AIG on this many threads (wall clock; 1: not)")
    ap.add_argument("--models-only", action="store_true",
                    help="only the cell models on the same rays (no OctoMap, no memory; "
                         "prints rays/s relative to the AIG, writes nothing)")
    ns = ap.parse_args()
    if ns.models_only:
        models_only(ns)
        return
    cfg = Config()
    gains = gains_for(cfg)
    names = list(SCENES) if ns.scene == "all" else [ns.scene]
    scenes = [run_scene(n, cfg, gains, ns, baselines=not ns.no_baselines and n == "long")
              for n in names]
    kg_ns, kgb_ns = gains_ns_per_call(gains)
    date = datetime.date.today().isoformat()
    lines = [
        SECTION, "",
        f"Measured {date} with `python bench/grid_vs_octomap.py` on {machine()}, "
        f"numba {numba.__version__}; load average (1, 5, 15 min) "
        + "; ".join(f"{sc['name']}: {sc['load_before']} before, {sc['load_after']} after"
                    for sc in scenes) + ".",
        f"Scenes ({ns.scans} scans x {ns.rays} rays, seed {SEED}; module docstring): `long`, a "
        f"sensor 1 m above a ground plane with six boxes, moving {STEP_M * 100:.0f} cm per "
        f"scan, ranges {RANGE_MIN_M}-{RANGE_MAX_M} m in every direction; `pitched`, a 2D lidar "
        f"(270 deg, pitched 30 deg down, 0.6 m up) on a walking base in a corridor, moving "
        f"{PITCHED_STEP_M * 100:.1f} cm per scan. Ray lengths p5-p95: "
        + "; ".join(f"{sc['name']} {sc['p5_p95_m'][0]:.2f}-{sc['p5_p95_m'][1]:.2f} m"
                    for sc in scenes) + ". AIG: full update (fuzzy gains from the shipped "
        f"rules, eq. 3 neighbourhood, meta), numba kernels warmed up. Rates are rays per second "
        f"of process CPU time (the machine is shared), best of {ns.repeats} runs; (a)-(c) on "
        f"one thread" + ("" if ns.threads == 1 else f"; (b'), (c') on {ns.threads} threads "
                         f"(AIGTOOL_GRID_THREADS), rays per second of wall-clock time against "
                         f"OctoMap's wall clock, which counts only when no other work shares "
                         f"the CPUs") + ".", "",
        "| scene | map | cells | rays/s | vs OctoMap | notes |",
        "|---|---|---|---|---|---|",
        *(row for sc in scenes for row in scene_rows(sc)), ""]
    for sc in scenes:
        r5 = sc["aig5"]["rays_per_s"] / sc["octo"]["rays_per_s"]
        r1 = sc["aig1"]["rays_per_s"] / sc["octo"]["rays_per_s"]
        scan_ms = 1e3 * sc["aig5"]["insert_s"] / ns.scans
        kg_ms = kgb_ns * sc["aig5"]["cells_per_scan"] / 1e6
        t8_ms = 1e3 * ns.rays / (8 * sc["octo"]["rays_per_s"])
        lines += [
            f"Scene `{sc['name']}`: target (b) >= 8x OctoMap "
            f"{'met' if r5 >= 8 else 'NOT met'} ({r5:.2f}x); (c) >= 3x "
            f"{'met' if r1 >= 3 else 'NOT met'} ({r1:.2f}x). Per scan (b) takes "
            f"{scan_ms:.2f} ms, of which the gains (`k_gains_many`, the arithmetic of "
            f"`k_gains_batch`: {kgb_ns:.0f} ns per call on random inputs) are at most "
            f"{kg_ms:.2f} ms "
            f"({sc['aig5']['cells_per_scan']:,.0f} cells, before the memo of equal inputs); "
            f"8x OctoMap means {t8_ms:.2f} ms per scan.", ""]
    lines += [
        f"The gain lookup: `k_gains` alone {kg_ns:.1f} ns per call, `k_gains_batch` with the "
        f"batch's constants from `gains_prep` (the arithmetic `k_gains_many` does for the "
        f"update; the same bits) "
        f"{kgb_ns:.1f} ns, random inputs, best of 3, alternating.", ""]
    lines += [
        "Memory of the AIG's base map at the end of each scene (blocks allocated on first "
        "touch, docs/storage.md; the block table and the pool up to its high water, per cell "
        "observed): " + "; ".join(
            f"{sc['name']} {key} {sc[key]['blocks']:,} blocks of "
            f"{'x'.join(map(str, sc[key]['block']))}, "
            f"{sc[key]['cell_bytes'] / max(1, sc[key]['observed']):.1f} B per observed cell"
            for sc in scenes for key in ("aig5", "aig1")) + " (`bench/memory.py` has the "
        "window cases).", ""]
    text = "\n".join(lines)
    print(text)
    if not ns.no_write:
        print(f"wrote {write_section(SECTION, text)}")


def models_only(ns: argparse.Namespace) -> None:
    """Print the rays/s of the AIG and of every baseline on the same rays (5 cm cubes)."""
    cfg = Config()
    gains = gains_for(cfg)
    origins, ends = make_scans(ns.scans, ns.rays)
    aig = run_aig(cfg, gains, 0.05, origins, ends, ns.repeats)
    print(f"{ns.scans} scans x {ns.rays} rays, 5 cm cubes, best of {ns.repeats}, process CPU")
    print(f"| aig | {aig['rays_per_s']:,.0f} | 1.00 | with scrolling "
          f"{aig['rays_per_s_with_scroll']:,.0f} |")
    for name in BASELINES:
        b = run_aig(cfg, gains, 0.05, origins, ends, ns.repeats,
                    lambda name=name: make_baseline(name))
        print(f"| {name} | {b['rays_per_s']:,.0f} | {b['rays_per_s'] / aig['rays_per_s']:.2f} | "
              f"with scrolling {b['rays_per_s_with_scroll']:,.0f} |")


if __name__ == "__main__":
    main()
