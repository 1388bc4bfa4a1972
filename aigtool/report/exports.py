"""The export registry: every file ``aigtool build`` (and ``aigtool live``) writes is one entry.

An :class:`Export` is a file name, a line saying what the file holds, and a writer that takes the
one common :class:`ExportContext` (everything a finished build knows) and the path to write.
:func:`write_exports` writes every registered export into the build's temporary directory, in
registry order, and ``timing.json`` last, so that its wall time covers all of them. Adding an
export (a Foxglove MCAP, an HTML report) is one :func:`register` call; docs/pipeline.md
"Adding an export" walks through it.

Every file but ``timing.json`` is a function of the log, the config, the rules and the version:
two builds of the same input give the same bytes (docs/pipeline.md, "Determinism").
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from aigtool.config import Config
from aigtool.errors import OutputError
from aigtool.report import builddir as names

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.grid.basemap import BaseMap
    from aigtool.grid.globalmap import Raster

__all__ = ["EXPORTS", "TIMING", "Export", "ExportContext", "exports", "register", "registered",
           "unregister", "write_exports"]


@dataclass
class ExportContext:
    """What every export of one build is written from.

    Attributes
    ----------
    cfg : Config
        The configuration the build used.
    provenance : dict of str to str
        Input, config and rules hashes and the tool version
        (:func:`aigtool.report.provenance.provenance`).
    summary : dict
        The content of ``summary.json`` (readings, map statistics, log defects, footholds).
    map_layers, map_meta : dict
        The layers and meta of ``map.aig``: base map, global map, provenance.
    base_map : BaseMap
        The final base map (the 3D window).
    raster : Raster
        The 2D map: global map and base-map window combined (the PNGs and ``elevation.ply``).
    decisions : sequence of Decision
        The foothold decisions (paper Alg. 2), in time order.
    foot_map_cells : int
        Cells per side of a foot map (``footholds.aig``).
    log_duration_s : float
        Time the log spans, seconds (the real-time factor of ``timing.json``).
    t0 : float
        ``time.perf_counter()`` at the start of the command (``timing.json``).
    draw_pictures : callable
        Returns (file name, PNG bytes) of the map pictures; called once, by the first
        :meth:`png`.
    trajectory : (ndarray, ndarray), optional
        The body path: times (N,) int64 ns and positions (N, 3) in the world frame
        (``path.csv``); empty when not given.
    """

    cfg: Config
    provenance: dict[str, str]
    summary: dict[str, Any]
    map_layers: dict[str, Any]
    map_meta: dict[str, Any]
    base_map: BaseMap
    raster: Raster
    decisions: Sequence[Any]
    foot_map_cells: int
    log_duration_s: float
    t0: float
    draw_pictures: Callable[[], list[tuple[str, bytes]]]
    trajectory: tuple[Any, Any] | None = None
    _pngs: dict[str, bytes] | None = field(default=None, repr=False)
    _timing: dict[str, Any] | None = field(default=None, repr=False)

    def png(self, name: str) -> bytes:
        """Return the PNG bytes of the map picture `name` (``elevation.png``, ...)."""
        if self._pngs is None:
            self._pngs = dict(self.draw_pictures())
        return self._pngs[name]

    def timing(self) -> dict[str, Any]:
        """Return ``timing.json``'s content, measured at the first call and then kept.

        ``wall_time_s`` is the time since :attr:`t0`; ``real_time_factor`` the log's duration
        over it (None for a zero wall time).
        """
        if self._timing is None:
            wall_s = time.perf_counter() - self.t0
            self._timing = {"wall_time_s": round(wall_s, 3),
                            "real_time_factor": round(self.log_duration_s / wall_s, 2)
                            if wall_s > 0 else None}
        return self._timing


Writer = Callable[[ExportContext, Path], None]
"""An export's writer: ``write(ctx, path)`` writes the file at `path` (which does not exist)."""


@dataclass(frozen=True)
class Export:
    """One file of a build directory.

    Attributes
    ----------
    name : str
        File name inside the build directory (unique in the registry).
    holds : str
        What the file holds, one line (the table of docs/pipeline.md).
    write : callable
        ``write(ctx, path)``: write the file at `path` from the :class:`ExportContext`. It must
        give the same bytes for the same context, and raise
        :class:`~aigtool.errors.OutputError` when it cannot write.
    """

    name: str
    holds: str
    write: Writer


# ---------------------------------------------------------------- the writers of a build

def _write_map(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.files import save_map

    save_map(path, ctx.map_layers, ctx.map_meta, force=False)


def _write_voxels(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.ply import write_voxels_ply

    bmap = ctx.base_map
    # the base map's cells in window order, as map.aig holds them (BaseMap.window_array), a
    # few x planes at a time when the layers come in pieces (BaseMap.layer_views): the
    # occupied cells are few, a copy of the window's occ and cred is 8 B per cell
    layers = [ctx.map_layers[k] for k in ("base/occ", "base/cred")]
    idx_l, occ_l, cred_l = [], [], []
    i0 = 0
    for occ, cred in zip(*(x.pieces() if hasattr(x, "pieces") else [np.asarray(x)]
                           for x in layers), strict=True):
        sel = occ >= bmap.occ_min
        idx_l.append(np.argwhere(sel) + [i0, 0, 0])
        occ_l.append(occ[sel])
        cred_l.append(cred[sel])
        i0 += occ.shape[0]
    idx = np.concatenate(idx_l)
    res = np.asarray(bmap.resolution_m)
    centers = (idx + np.asarray(bmap.origin_index) + 0.5) * res
    write_voxels_ply(path, centers, np.concatenate(occ_l), np.concatenate(cred_l),
                     frame=ctx.cfg.pose.world_frame)


def _write_elevation_mesh(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.ply import write_elevation_mesh_ply

    r = ctx.raster
    res_xy = r.resolution_m
    write_elevation_mesh_ply(path, r.elevation_m, r.credibility,
                             origin_xy_m=(r.gx0 * res_xy, r.gy0 * res_xy), resolution_m=res_xy,
                             cred_min=ctx.cfg.grid.cred_min, frame=ctx.cfg.pose.world_frame)


def _write_decisions_csv(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.decisions import decision_rows, decisions_csv
    from aigtool.report.files import write_bytes_atomic

    write_bytes_atomic(path, decisions_csv(decision_rows(ctx.decisions)).encode(), False)


def _write_foot_maps(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.decisions import footholds_layers
    from aigtool.report.files import save_map

    layers, meta = footholds_layers(ctx.decisions, ctx.cfg.footholds, ctx.provenance,
                                    n_cells=ctx.foot_map_cells)
    save_map(path, layers, meta, force=False)


def pyramid_layers(ctx: ExportContext) -> tuple[dict[str, Any], dict[str, Any]]:
    """Return the layers and meta of ``pyramid.aig``: the 2D map and its coarser levels.

    Level 0 is the build's 2D map (global map and base-map window combined); level k + 1
    merges 2 x 2 cells of level k (paper III-B, last paragraph: the elevation is the highest
    defined height, the credibility the mean; docs/grid.md).
    """
    from aigtool.grid.pyramid import raster_pyramid

    levels = raster_pyramid(ctx.raster)
    layers: dict[str, Any] = {}
    geometry = []
    for k, lv in enumerate(levels):
        layers[f"level{k}/elevation_m"] = lv.elevation_m
        layers[f"level{k}/credibility"] = lv.credibility
        geometry.append({"gx0": int(lv.gx0), "gy0": int(lv.gy0),
                         "resolution_m": float(lv.resolution_m)})
    meta = {"aigtool": {"kind": "pyramid"}, "provenance": ctx.provenance,
            "pyramid": {"levels": geometry, "frame": ctx.cfg.pose.world_frame}}
    return layers, meta


def _write_pyramid(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.files import save_map

    layers, meta = pyramid_layers(ctx)
    save_map(path, layers, meta, force=False)


def path_csv(t_ns: Any, xyz_m: Any) -> str:
    """Return the text of ``path.csv``: a header ``t_ns,x,y,z`` and one row per body pose.

    Positions in metres with 6 decimals (a micrometre), world frame; the rows in time order.
    ``aigtool metrics`` reads it as the build's own path (docs/metrics.md).

    Examples
    --------
    >>> print(path_csv(np.array([5]), np.array([[1.0, 2.0, 0.25]])), end="")
    t_ns,x,y,z
    5,1.000000,2.000000,0.250000
    """
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    p = np.asarray(xyz_m, dtype=np.float64).reshape(-1, 3)
    if len(t) != len(p):
        raise ValueError(f"path_csv: {len(t)} times but {len(p)} positions")
    # One %-format of the whole table: the same text as a format() per value ("%.6f" and
    # ":.6f" are the same conversion of a float), in about half the time (a 10-minute walk
    # has 30,000 poses).
    values: list[Any] = [None] * (4 * len(t))
    values[0::4] = t.tolist()
    for k in range(3):
        values[k + 1::4] = p[:, k].tolist()
    return "t_ns,x,y,z\n" + ("%d,%.6f,%.6f,%.6f\n" * len(t)) % tuple(values)


def _write_path(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.files import write_bytes_atomic

    t, p = ctx.trajectory if ctx.trajectory is not None else (np.zeros(0), np.zeros((0, 3)))
    write_bytes_atomic(path, path_csv(t, p).encode(), False)


def _write_png(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.files import write_bytes_atomic

    write_bytes_atomic(path, ctx.png(path.name), False)


def _json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode()


def _write_summary(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.files import write_bytes_atomic

    write_bytes_atomic(path, _json_bytes(ctx.summary), False)


def _write_timing(ctx: ExportContext, path: Path) -> None:
    from aigtool.report.files import write_bytes_atomic

    write_bytes_atomic(path, _json_bytes(ctx.timing()), False)


EXPORTS: list[Export] = [
    Export(names.MAP_AIG, "base map (3D window at the end of the log) and global map (every "
           "column that left the window), provenance; see `map-format.md`", _write_map),
    Export(names.MAP_PLY, "the cells of the final base-map window with occ >= `grid.occ_min`, "
           "with `occupancy` and `credibility` per vertex", _write_voxels),
    Export(names.ELEVATION_PLY, "the 2D map as a surface mesh", _write_elevation_mesh),
    Export(names.DECISIONS_CSV, "one row per foothold decision (paper Alg. 2); see "
           "`footholds.md`", _write_decisions_csv),
    Export(names.FOOTHOLDS_AIG, "the foot map of every decision; see `footholds.md`",
           _write_foot_maps),
    Export(names.PATH_CSV, "the body path: `t_ns,x,y,z` per pose, world frame (the path "
           "`aigtool metrics` uses without `--truth`); see `metrics.md`", _write_path),
    # The pictures come after the map files: a build's worker draws them meanwhile.
    Export(names.PYRAMID_AIG, "the 2D map and its coarser levels, 2 x 2 cells merged per "
           "level (paper III-B); see `map-format.md`", _write_pyramid),
    Export(names.ELEVATION_PNG, "the 2D map of global map and base-map window combined "
           "(freshest data wins), coloured by height, unclassified cells white", _write_png),
    Export(names.CREDIBILITY_PNG, "the same 2D map coloured by credibility", _write_png),
    Export(names.SUMMARY_JSON, "readings used and dropped per sensor, cells defined / "
           "classified, credibility statistics, log defects, foothold counts, provenance",
           _write_summary),
]
"""The registered exports, in the order they are written (:data:`TIMING` comes after them)."""

TIMING = Export(names.TIMING_JSON, "`wall_time_s` and `real_time_factor` of the command: the "
                "one file that differs between two builds of the same input", _write_timing)
"""``timing.json``: written after every registered export, so that its time covers them."""


def exports() -> list[Export]:
    """Return every export of a build in writing order: the registry, then :data:`TIMING`.

    Examples
    --------
    >>> [e.name for e in exports()][:2]
    ['map.aig', 'map.ply']
    >>> exports()[-1].name
    'timing.json'
    """
    return [*EXPORTS, TIMING]


def register(export: Export) -> Export:
    """Return `export` after adding it to the registry (it is written after those before it).

    Raises
    ------
    ValueError
        An export of that name is registered already, or the name is not a plain file name.
    """
    if export.name in {e.name for e in exports()}:
        raise ValueError(f"an export named {export.name!r} is registered already")
    if Path(export.name).name != export.name or export.name.startswith("."):
        raise ValueError(f"an export's name is a plain file name, got {export.name!r}")
    EXPORTS.append(export)
    return export


def unregister(name: str) -> None:
    """Remove the export `name` from the registry (a no-op when it is not registered)."""
    EXPORTS[:] = [e for e in EXPORTS if e.name != name]


@contextlib.contextmanager
def registered(*extra: Export) -> Iterator[None]:
    """Within the block, the registry holds `extra` too (for tests and one-off tools).

    Examples
    --------
    >>> toy = Export("toy.txt", "a toy", lambda ctx, path: path.write_text("hi"))
    >>> with registered(toy):
    ...     "toy.txt" in [e.name for e in exports()]
    True
    >>> "toy.txt" in [e.name for e in exports()]
    False
    """
    added = [register(e) for e in extra]
    try:
        yield
    finally:
        for e in added:
            unregister(e.name)


def write_exports(ctx: ExportContext, out_dir: Path) -> list[Path]:
    """Return the paths written after writing every export of :func:`exports` into `out_dir`.

    `out_dir` is the build's fresh temporary directory (:func:`aigtool.report.files.
    atomic_output_dir`); no file in it exists yet.

    Raises
    ------
    OutputError
        A writer could not write its file, or wrote nothing at its path.
    """
    written = []
    for export in exports():
        path = out_dir / export.name
        export.write(ctx, path)
        if not path.is_file():
            raise OutputError(f"{path}: the export {export.name!r} wrote no file")
        written.append(path)
    return written
