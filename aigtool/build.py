"""`aigtool build`: a log in, the AIG rebuilt deterministically, maps and tables out.

The library side of the command: :func:`run_build` reads the log, orders its records, drives
the pipeline and writes every output into a temporary directory that is renamed into place only
when all of it is complete. The CLI adds the progress bar and the summary table.
"""

from __future__ import annotations

import importlib
import os
import sys
import time
import types
from collections import ChainMap
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from aigtool import __version__
from aigtool.buildsummary import build_summary, no_usable_sensor
from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.grid.fuzzy import RuleSet
from aigtool.grid.globalmap import combined_raster
from aigtool.ingest.log import LogReader
from aigtool.ingest.order import CLOCK_RESTART_NS, REORDER_WINDOW_NS, OrderCounts, sorted_records
from aigtool.ingest.records import Record, collector_paused
from aigtool.ingest.table import gathered
from aigtool.pipeline import LiftOff, Pipeline
from aigtool.report.builddir import BuildDir
from aigtool.robot.framepose import PoseError, PosePlan, plan_pose

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.footholds import DecisionRecorder, foot_map_cells
    from aigtool.report.exports import ExportContext
    from aigtool.report.openbuild import Build
    from aigtool.report.pictures import (
        MapPictures,
        PictureJob,
        draw_pictures,
        titled_picture_jobs,
    )
else:
    # Imported on first call: `aigtool info` imports this module for its read pass and pose
    # plan, and needs neither the foothold decisions nor the pictures (their modules, and the
    # multiprocessing the pictures' worker loads, cost ~15 ms of its start).
    def _on_first_use(module: str, name: str) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            return getattr(importlib.import_module(module), name)(*args, **kwargs)
        return call

    DecisionRecorder = _on_first_use("aigtool.footholds", "DecisionRecorder")
    foot_map_cells = _on_first_use("aigtool.footholds", "foot_map_cells")
    MapPictures = _on_first_use("aigtool.report.pictures", "MapPictures")
    draw_pictures = _on_first_use("aigtool.report.pictures", "draw_pictures")
    titled_picture_jobs = _on_first_use("aigtool.report.pictures", "titled_picture_jobs")

CHUNK_RECORDS = 20_000
"""Records per pipeline chunk: big enough to vectorise, small enough for a lively progress bar."""


@dataclass
class BuildOutcome:
    """What a build produced: its directory, ``summary.json`` and ``timing.json``."""

    out_dir: Path
    summary: dict[str, Any]
    timing: dict[str, Any]


def default_out_dir(log_path: Path) -> Path:
    """Return ``aigtool-out/<log name>``: the log's file or folder name without its suffix."""
    name = log_path.name
    for suffix in (".mcap", ".bag", ".serial", ".db3", ".zstd"):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
    return Path("aigtool-out") / (name or "log")


def remember_latest(out_dir: Path) -> None:
    """Record `out_dir` as the latest build (:meth:`BuildDir.remember_as_latest`).

    A failure is one warning line on stderr: the build's outputs are complete by then.
    """
    why = BuildDir(out_dir).remember_as_latest()
    if why is not None:
        print(f"aigtool: warning: {why}", file=sys.stderr)


# The compiled kernels a build calls from Python (module, name), in the order of their first
# calls: their numba cache index files tell whether the first build still has to compile them
# (~25 s) or finds them cached. tests/test_build_kernels.py checks that a build of the sample
# calls these and no other.
BUILD_KERNELS = (("aigtool.robot.attitude", "_attitude_kernel"),
                 ("aigtool.robot.pose", "_leg_odometry_kernel"),
                 ("aigtool.grid.integrate", "_many_kernel"),
                 ("aigtool.grid.elevation", "_elevation_kernel"),
                 ("aigtool.grid.blocks", "clear_box"),
                 ("aigtool.footholds.fast", "_decide_at_kernel"),
                 ("aigtool.grid.unroll", "unroll_field"))


def grid_kernels_cold() -> bool:
    """Return whether a build's kernels are not yet in numba's cache (the first build compiles).

    Looks for the cache index file of each kernel's dispatcher (in ``__pycache__`` or
    ``NUMBA_CACHE_DIR``); a kernel without a disk cache, or any failure to tell, counts as warm
    so that nothing is said by mistake.
    """
    import importlib

    for module, name in BUILD_KERNELS:
        try:
            disp = getattr(importlib.import_module(module), name)
            index = Path(disp._cache._cache_file._index_path)
        except (AttributeError, ImportError):
            continue
        if not index.exists():
            return True
    return False


def _chunks(items: Sequence[Record], size: int) -> Iterator[Sequence[Record]]:
    for start in range(0, len(items), size):
        yield items[start:start + size]


@dataclass
class LogData:
    """A log read whole and put in apply order (:func:`aigtool.ingest.order.sorted_records`)."""

    ordered: Sequence[Record]
    """A list, or a RecordTable (ingest/table.py) where the reader gave columns."""
    late: int
    format: str
    defects: Any
    counts: OrderCounts = field(default_factory=OrderCounts)
    account: dict[str, Any] = field(default_factory=dict)
    """The message count and why the records differ from it (ingest/account.py)."""


def read_log(log_path: Path, cfg: Config) -> LogData:
    """Return the records of `log_path` in apply order, with the late count, format and defects.

    Raises
    ------
    IngestError
        The log cannot be read.
    """
    from aigtool.ingest.detect import open_log

    with open_log(log_path, cfg=cfg) as reader:
        return read_records(reader)


def read_records(reader: LogReader, times: dict[str, Any] | None = None) -> LogData:
    """Return the records of an open log in apply order (:func:`read_log`, one pass).

    `times`, if given, receives the log time of every message per topic, as
    :meth:`~aigtool.ingest.log.LogReader.record_blocks` fills it (``aigtool info`` reads the
    log once for both).

    Raises
    ------
    IngestError
        The log cannot be read.
    """
    from aigtool.ingest.account import record_account

    # Hundreds of thousands of records that all stay alive and form no reference cycle: while
    # they are made, the cyclic garbage collector would only scan them again and again (a
    # fifth of the reading time).
    with collector_paused():
        records = gathered(reader.record_blocks(times))
        log_format = reader.format
        defects = reader.defects
        window = reader.reorder_window_ns
        account = record_account(reader, records)
        # One robot clock (a serial capture): a restart of it starts a new segment.
        restart = CLOCK_RESTART_NS if log_format == "serial" else None
        counts = OrderCounts()
        ordered, late = sorted_records(records, REORDER_WINDOW_NS if window is None else window,
                                       restart, counts)
    return LogData(ordered, late, log_format, defects, counts, account)


def run_pipeline(ordered: Sequence[Record], cfg: Config, rules: RuleSet, *,
                 on_liftoff: Callable[[Pipeline, LiftOff], None] | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 cell_model: Any = None, log_path: Path | None = None) -> Pipeline:
    """Return the pipeline after feeding it `ordered` (in chunks of :data:`CHUNK_RECORDS`).

    The one replay loop: ``build`` and ``footholds`` (when it recomputes) both use it, so a
    replay sees exactly what the build saw. `on_liftoff` goes to :class:`Pipeline`;
    `progress` is called as ``progress(done, total)`` in records. `cell_model` is a baseline
    of :mod:`aigtool.grid.models` (None: the AIG). `log_path` names the log in an error.
    """
    plan = pose_plan_for(cfg, ordered, log_path)
    pipe = Pipeline(cfg, rules, pose_source=plan.source, on_liftoff=on_liftoff,
                    cell_model=cell_model, tf_buffer=plan.buffer)
    pipe.pose_plan = plan
    done = 0
    for chunk in _chunks(ordered, CHUNK_RECORDS):
        pipe.feed(chunk)
        done += len(chunk)
        if progress is not None:
            progress(done, len(ordered))
    return pipe


def pose_source_for(cfg: Config, records: Sequence[Record]) -> str:
    """Return the pose source for a log: the configured one, or for "auto" what the log has.

    Raises
    ------
    IngestError
        The pose cannot come from this log (:func:`aigtool.robot.framepose.plan_pose`).
    """
    return pose_plan_for(cfg, records).source


def pose_plan_for(cfg: Config, records: Sequence[Record], log_path: Path | None = None
                  ) -> PosePlan:
    """Return the pose plan of a log (docs/frames.md); a bad TF is an IngestError.

    Raises
    ------
    IngestError
        TF has a cycle, or the configured frames are in no TF message or in different trees:
        one line naming the frame (and `log_path`).
    """
    try:
        return plan_pose(cfg.pose, records)
    except PoseError as exc:
        where = f"{log_path}: " if log_path is not None else ""
        raise IngestError(f"{where}{exc}") from None


def map_layers(pipe: Pipeline, provenance: dict[str, str]
               ) -> tuple[Mapping[str, Any], dict[str, Any]]:
    """Return the layers and meta of ``map.aig``: base map, global map and provenance.

    The global layers hold the window's surface too, not only what scrolled out
    (docs/storage.md, "The global map at the end of a build").

    A baseline model's map also records ``model`` (name and parameters; docs/models.md); a
    map without it is the AIG's. The base map's layers are unrolled when read
    (:meth:`~aigtool.grid.basemap.BaseMap.layer_views`): use the mapping before the pipeline
    goes on.
    """
    meta: dict[str, Any] = {"aigtool": {"tool_version": __version__, "kind": "build"},
                            "provenance": provenance}
    if pipe.cell_model is not None and pipe.cell_model.name != "aig":
        meta["model"] = {"name": pipe.cell_model.name, "params": pipe.cell_model.params()}
    whole = pipe.global_map if pipe.base_map is None else pipe.base_map.global_with_window()
    lg, mg = whole.to_layers()
    if pipe.base_map is None:
        layers: Mapping[str, Any] = lg
    else:
        # The base layers unroll one at a time while map.aig is written (layer_views): the
        # peak of a build with a large window (docs/storage.md). Names do not collide.
        meta.update(pipe.base_map.layers_meta())
        layers = ChainMap(lg, pipe.base_map.layer_views())  # type: ignore[arg-type]
    meta.update(mg)
    return layers, meta


def run_build(log_path: Path, out_dir: Path, cfg: Config, rules: RuleSet, *, force: bool,
              progress: Callable[[int, int], None] | None = None,
              t_start: float | None = None, model: str = "aig",
              remember: bool = True,
              stage: Callable[[str], None] | None = None) -> BuildOutcome:
    """Return the outcome of building the AIG of `log_path` into `out_dir`.

    Parameters
    ----------
    log_path : Path
        An MCAP file, a ROS 2 bag folder, a ROS 1 bag or a serial capture.
    out_dir : Path
        Output directory; must not exist unless `force`.
    cfg, rules
        Configuration and parsed fuzzy rules.
    force : bool
        Replace an existing `out_dir` (only once the new one is complete).
    progress : callable, optional
        Called as ``progress(done, total)`` in records while the pipeline runs.
    stage : callable, optional
        Called as ``stage(name)`` when a stage starts: reading the log, mapping, writing the
        outputs (the command's progress display, aigtool/commands/progress.py).
    t_start : float, optional
        ``time.perf_counter()`` at process start, so that ``real_time_factor`` covers the whole
        command (imports included); defaults to the start of this call.
    model : str
        The cell model (:data:`aigtool.grid.models.MODEL_NAMES`; default the AIG).
    remember : bool
        Record `out_dir` as the latest build (``aigtool-out/latest`` in the working directory);
        ``aigtool batch`` builds many at once and remembers none.

    Raises
    ------
    IngestError
        The log cannot be read, or holds no sensor aigtool can map with.
    OutputError
        `out_dir` exists without `force`, or cannot be written.
    """
    from aigtool.report.files import check_replaceable, protected_inputs

    t0 = time.perf_counter() if t_start is None else t_start
    with protected_inputs(log_path, cfg.rules or None):
        if out_dir.exists() and not force:
            from aigtool.errors import OutputError
            raise OutputError(f"{out_dir} exists; use --force to overwrite")
        # Before any work: --force must never replace a directory that holds the log.
        check_replaceable(out_dir, directory=True)
        outcome = _run_build(log_path, out_dir, cfg, rules, force=force, progress=progress,
                             t0=t0, model=model, stage=stage or no_stage)
    if remember:
        remember_latest(out_dir)
    return outcome


def _run_build(log_path: Path, out_dir: Path, cfg: Config, rules: RuleSet, *, force: bool,
               progress: Callable[[int, int], None] | None, t0: float,
               model: str = "aig", stage: Callable[[str], None]) -> BuildOutcome:
    from aigtool.grid.budget import check_window_memory
    from aigtool.grid.models import check_model, make_baseline
    from aigtool.report.provenance import provenance

    cell_model = None if check_model(model) == "aig" else make_baseline(model)
    check_window_memory(cfg.grid)  # before the log is read (the pipeline checks it again)

    pictures = MapPictures()
    try:
        stage("reading the log")
        log = read_log(log_path, cfg)
        recorder = DecisionRecorder(cfg.footholds)
        stage("mapping")
        pipe = run_pipeline(log.ordered, cfg, rules, on_liftoff=recorder, progress=progress,
                            cell_model=cell_model, log_path=log_path)
        stage("writing the outputs")
        ctx = export_build(out_dir, pipe, recorder, log_path=log_path, log_format=log.format,
                           defects=log.defects, late=log.late,
                           prov=provenance(log_path, cfg, rules), force=force, t0=t0,
                           pictures=pictures, order_counts=log.counts, account=log.account)
    finally:
        pictures.close()
    return BuildOutcome(out_dir, ctx.summary, ctx.timing())


def no_stage(name: str) -> None:
    """Announce nothing: the `stage` of a caller without a progress display."""


def write_build(out_dir: Path, pipe: Pipeline, recorder: DecisionRecorder, *, log_path: Path,
                log_format: str, defects: Any, late: int, prov: dict[str, str], force: bool,
                t0: float, extra: dict[str, Any] | None = None,
                pictures: MapPictures | None = None,
                order_counts: OrderCounts | None = None) -> dict[str, Any]:
    """Write every export of a finished pipeline into `out_dir` at once; return the summary.

    The files (:func:`aigtool.report.exports.exports`) appear together (a temporary directory
    renamed into place) and only if all of them could be written. `extra` goes into
    summary.json beside the build's own sections (``aigtool live`` adds its session figures
    there); ``timing.json`` covers the time since `t0` (a ``time.perf_counter()`` value).
    `pictures` draws the PNGs in its worker; without it they are drawn here.

    Raises
    ------
    IngestError
        Nothing could be mapped (no usable sensor).
    OutputError
        `out_dir` exists without `force`, or cannot be written.
    """
    return export_build(out_dir, pipe, recorder, log_path=log_path, log_format=log_format,
                        defects=defects, late=late, prov=prov, force=force, t0=t0,
                        extra=extra, pictures=pictures, order_counts=order_counts).summary


def export_build(out_dir: Path, pipe: Pipeline, recorder: DecisionRecorder, *,
                 log_path: Path, log_format: str, defects: Any, late: int,
                 prov: dict[str, str], force: bool, t0: float,
                 extra: dict[str, Any] | None = None,
                 pictures: MapPictures | None = None,
                 order_counts: OrderCounts | None = None,
                 account: dict[str, Any] | None = None) -> ExportContext:
    """Return the context the exports were written from, after doing :func:`write_build`'s work.

    The same as :func:`write_build`, for a caller that wants more than the summary: the
    context's :meth:`~aigtool.report.exports.ExportContext.timing` is ``timing.json``.
    `account` (:attr:`LogData.account`) goes into summary.json's ``log`` section.
    """
    from aigtool.report import files as outfiles
    from aigtool.report.decisions import decision_counts
    from aigtool.report.exports import ExportContext, write_exports

    cfg = pipe.cfg
    used = {k: v.used for k, v in pipe.counts.items()}
    if pipe.base_map is None or not any(used.values()):
        raise IngestError(no_usable_sensor(log_path, pipe, log_format, defects))
    raster = combined_raster(pipe.global_map, pipe.base_map)
    jobs = _picture_jobs(pipe, raster, cfg, log_path)
    if pictures is not None:
        pictures.draw(jobs)
    layers, meta = map_layers(pipe, prov)
    duration_s = ((pipe.last_t_ns or 0) - (pipe.first_t_ns or 0)) * 1e-9
    summary = build_summary(pipe, log_path, log_format, defects, late, raster, prov, duration_s)
    counts = order_counts or OrderCounts()
    summary["log"]["clock_restarts"] = counts.restarts
    summary["log"]["stamps_refused"] = counts.stamps_refused
    summary["log"].update(account or {})
    summary["footholds"] = decision_counts(recorder.decisions)
    if extra:
        summary.update(extra)
    ctx = ExportContext(
        cfg=cfg, provenance=prov, summary=summary, map_layers=layers, map_meta=meta,
        base_map=pipe.base_map, raster=raster, decisions=recorder.decisions,
        foot_map_cells=foot_map_cells(cfg.footholds.map_size_m, cfg.footholds.cell_m),
        log_duration_s=duration_s, t0=t0,
        draw_pictures=pictures.result if pictures is not None else lambda: draw_pictures(jobs),
        trajectory=pipe.trajectory)
    with outfiles.atomic_output_dir(out_dir, force) as tmp:
        write_exports(ctx, tmp)
    return ctx


def _picture_jobs(pipe: Pipeline, raster: Any, cfg: Config, log_path: Path) -> list[PictureJob]:
    duration_s = ((pipe.last_t_ns or 0) - (pipe.first_t_ns or 0)) * 1e-9
    return titled_picture_jobs(raster, pipe.trajectory[1], cfg, log_path.name, duration_s)


# ---------------------------------------------------------------- the Python API

def _python_config(config: Config | str | os.PathLike[str] | None) -> Config:
    """Return `config` as a Config: given, read from a TOML file, or the defaults."""
    from aigtool.config import load_config

    if config is None or isinstance(config, Config):
        return config if config is not None else Config()
    return load_config(Path(config))


def python_build(log: str | os.PathLike[str],
                 config: Config | str | os.PathLike[str] | None = None, *,
                 out: str | os.PathLike[str] | None = None,
                 rules: str | os.PathLike[str] | None = None, force: bool = False) -> Build:
    """Return the build of `log` after running it, as ``aigtool build`` does.

    ``aigtool.build(...)`` of the Python API (docs/python-api.md). The same code as the
    command (:func:`run_build`): same outputs, same bytes.

    Parameters
    ----------
    log : path
        An MCAP file, a ROS 2 bag folder, a ROS 1 bag or a serial capture.
    config : Config, path or None
        A :class:`aigtool.config.Config`, a TOML file (``aigtool config --defaults``), or
        None for the defaults.
    out : path, optional
        The output directory; default ``aigtool-out/<log name>``, as the command.
    rules : path, optional
        A fuzzy rules file replacing the shipped rules (as ``--rules``).
    force : bool
        Replace an existing output directory (only once the new one is complete).

    Raises
    ------
    aigtool.errors.AigtoolError
        The log cannot be read, nothing could be mapped, or `out` exists without `force`.

    Examples
    --------
    >>> import aigtool
    >>> b = aigtool.build("sample_logs/outdoor/outdoor.mcap", out="/tmp/outdoor",
    ...                   force=True)                         # doctest: +SKIP
    >>> b.summary["map"]["cells_classified"]                  # doctest: +SKIP
    """
    from aigtool.report.files import protected_inputs
    from aigtool.report.openbuild import open_build
    from aigtool.rules import load_rules

    cfg = _python_config(config)
    if rules is not None:
        cfg.rules = str(rules)
    log_path = Path(log)
    target = Path(out) if out is not None else default_out_dir(log_path)
    config_file = Path(config) if isinstance(config, (str, os.PathLike)) else None
    with protected_inputs(log_path, config_file):
        outcome = run_build(log_path, target, cfg, load_rules(cfg.rules or None), force=force)
    return open_build(outcome.out_dir)


class _CallableModule(types.ModuleType):
    """This module, callable: ``aigtool.build(log, config=...)`` is :func:`python_build`.

    ``aigtool.build`` names this module once anything has imported it, so the Python API's
    ``aigtool.build(...)`` (docs/python-api.md) is the module's call.
    """

    def __call__(self, log: Any, config: Any = None, **kwargs: Any) -> Any:
        return python_build(log, config, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
