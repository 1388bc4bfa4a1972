"""Files of a simulated run: the logs, survey.ply, survey.csv, truth.csv and sim.json.

:func:`write_outputs` builds everything in a temporary sibling of the output directory and
renames it into place when complete (:func:`aigtool.report.files.atomic_output_dir`). The
columns are documented in docs/simulator.md. Every file is deterministic: fixed float
formatting, no times, no host names.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from aigtool import __version__
from aigtool.config import Config
from aigtool.errors import OutputError
from aigtool.report.files import atomic_output_dir
from aigtool.sim.names import FORMATS
from aigtool.sim.simulate import Simulation

__all__ = ["FORMATS", "log_file_name", "ply_bytes", "survey_csv", "truth_csv",
           "write_outputs"]



def log_file_name(terrain: str, fmt: str) -> str:
    """Return the file (or, for ros2, folder) name of a log format: e.g. ``parcours.mcap``."""
    names = {"mcap": f"{terrain}.mcap", "ros2": f"{terrain}_ros2", "ros1": f"{terrain}.bag",
             "serial": f"{terrain}.serial"}
    if fmt not in names:
        raise ValueError(f"unknown log format {fmt!r}; expected one of {', '.join(FORMATS)}")
    return names[fmt]


def ply_bytes(points_m: NDArray[np.float64], comment: str) -> bytes:
    """Return a binary little-endian PLY point cloud of `points_m` (N, 3) as float32 x, y, z."""
    pts = np.ascontiguousarray(points_m, dtype="<f4")
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"comment {comment}\n"
              f"element vertex {pts.shape[0]}\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    return header.encode("ascii") + pts.tobytes()


def survey_csv(points_m: NDArray[np.float64]) -> bytes:
    """Return the survey as CSV text ``x,y,z`` (metres, odom), 0.1 mm resolution."""
    lines = ["x,y,z"]
    lines.extend(f"{x:.4f},{y:.4f},{z:.4f}" for x, y, z in points_m.tolist())
    return ("\n".join(lines) + "\n").encode("ascii")


def truth_csv(sim: Simulation) -> bytes:
    """Return truth.csv: body poses and foot touch-downs in one table with a `kind` column.

    Columns ``kind,t_ns,leg,x,y,z,roll,pitch,yaw``: kind ``body`` rows give base_link's origin
    and roll, pitch, yaw in odom at every 50 Hz tick (leg empty); kind ``touchdown`` rows give
    a sole's position in odom when it is set down (roll, pitch, yaw empty; the feet standing at
    the start are listed at the first tick). Rows are sorted by t_ns, body before touchdown,
    then legs in LF LM LR RF RM RR order.
    """
    tr = sim.truth
    rows: list[tuple[int, int, int, str]] = []
    for k, (t, p, a) in enumerate(zip(tr.body_t_ns.tolist(), tr.body_xyz_m.tolist(),
                                      tr.body_rpy_rad.tolist(), strict=True)):
        rows.append((t, 0, k, f"body,{t},,{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},"
                              f"{a[0]:.8f},{a[1]:.8f},{a[2]:.8f}"))
    for k, (t, leg, p) in enumerate(zip(tr.touchdown_t_ns.tolist(), tr.touchdown_leg,
                                        tr.touchdown_xyz_m.tolist(), strict=True)):
        rows.append((t, 1, k, f"touchdown,{t},{leg},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f},,,"))
    rows.sort(key=lambda r: r[:3])
    text = "kind,t_ns,leg,x,y,z,roll,pitch,yaw\n" + "\n".join(r[3] for r in rows) + "\n"
    return text.encode("ascii")


def _sha256_path(path: Path) -> str:
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for f in files:
        if path.is_dir():
            h.update(f.relative_to(path).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
    return h.hexdigest()


def is_empty_dir(path: Path) -> bool:
    """Return whether `path` is a real (not linked) directory with nothing in it."""
    return path.is_dir() and not path.is_symlink() and not any(path.iterdir())


def write_outputs(sim: Simulation, out_dir: str | Path, formats: Sequence[str], *,
                  cfg: Config, force: bool = False, write_survey_csv: bool = True
                  ) -> dict[str, Any]:
    """Write a run's logs, survey, truth and sim.json into `out_dir`; return sim.json's content.

    Parameters
    ----------
    sim : Simulation
    out_dir : path
        Created; an existing non-empty directory is replaced only with `force` (the old one is
        removed only after the new one is complete).
    formats : sequence of str
        Any of :data:`FORMATS`, each at most once.
    cfg : Config
        The configuration of the run (topic names; its hash goes into sim.json).
    write_survey_csv : bool
        Also write survey.csv (survey.ply is always written).

    Raises
    ------
    OutputError
        `out_dir` exists and is not empty without `force`, or a file cannot be written.
    ValueError
        An unknown or repeated format.
    """
    fmts = list(formats)
    for f in fmts:
        log_file_name(sim.settings.terrain, f)
    if len(set(fmts)) != len(fmts):
        raise ValueError(f"formats repeat: {', '.join(fmts)}")
    final = Path(out_dir)
    if final.exists() and not final.is_dir():
        raise OutputError(f"{final} exists and is not a directory")
    # An existing empty directory holds nothing to lose: replace it without --force.
    replace_ok = force or is_empty_dir(final)
    files: dict[str, str] = {}
    try:
        with atomic_output_dir(final, replace_ok) as tmp:
            meta = write_all_outputs(sim, tmp, fmts, cfg, write_survey_csv, files)
    except OSError as exc:
        raise OutputError(f"{final}: cannot write the simulator's outputs: "
                          f"{exc.strerror or exc}") from None
    return meta


def write_all_outputs(sim: Simulation, tmp: Path, fmts: list[str], cfg: Config,
                      write_survey_csv: bool, files: dict[str, str]) -> dict[str, Any]:
    """Write the logs in `fmts`, the survey, truth.csv and sim.json into `tmp`; return the meta.

    `files` receives the SHA-256 of each file written, by name.
    """
    terrain = sim.settings.terrain
    for fmt in fmts:
        target = tmp / log_file_name(terrain, fmt)
        if fmt == "serial":
            target.write_bytes(sim.serial_bytes)
        else:
            # Imported here: the ROS libraries cost time that a serial-only run need not pay.
            from aigtool.ingest.writers import write_log
            write_log(sim.log_records, target, fmt, cfg=cfg)
        files[target.name] = _sha256_path(target)
    outputs: dict[str, bytes] = {
        "survey.ply": ply_bytes(sim.survey_xyz_m, f"aigtool simulate survey of terrain "
                                                  f"{terrain}, frame odom, metres"),
        "truth.csv": truth_csv(sim),
    }
    if write_survey_csv:
        outputs["survey.csv"] = survey_csv(sim.survey_xyz_m)
    for name, data in outputs.items():
        (tmp / name).write_bytes(data)
        files[name] = hashlib.sha256(data).hexdigest()
    meta = {
        "tool": "aigtool simulate",
        "version": __version__,
        "settings": sim.settings.as_dict(),
        "formats": fmts,
        "config_sha256": cfg.sha256(),
        "stats": sim.stats,
        "files": dict(sorted(files.items())),
    }
    (tmp / "sim.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n",
                                  encoding="utf-8")
    return meta
