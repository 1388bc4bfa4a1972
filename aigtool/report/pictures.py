"""The PNG maps of a build: the drawing jobs, and the worker process that draws them.

``elevation.png`` and ``credibility.png`` (docs/pipeline.md, "Outputs of `aigtool build`") are
drawn by :func:`aigtool.report.png.map_png` from the build's 2D raster. :class:`MapPictures`
forks one worker when the build starts, so that importing matplotlib overlaps the mapping; when
the raster is final the worker forks once more and the two processes draw the two maps at once
(:func:`draw_pictures_in_parallel`), while the build writes its other files. Each child dies
with its parent (:mod:`aigtool.report.children`); docs/pipeline.md, "The PNG maps".
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import threading
from collections.abc import Sequence
from typing import Any

from aigtool.config import Config
from aigtool.report.children import bind_to_parent, fork_bound

__all__ = ["MapPictures", "PictureJob", "draw_pictures", "draw_pictures_in_parallel",
           "picture_jobs", "titled_picture_jobs"]

PictureJob = tuple[str, str, dict[str, Any]]
"""One PNG map to draw: file name, kind (elevation, credibility), the rest of the arguments."""


def picture_jobs(raster: Any, trajectory_m: Any, cfg: Config, what: str) -> list[PictureJob]:
    """Return the jobs of ``elevation.png`` and ``credibility.png`` of `raster`.

    `trajectory_m` is the body trajectory (N, 3) in the world, drawn as the robot's path;
    `what` ends the titles.
    """
    res = raster.resolution_m
    origin = (raster.gx0 * res, raster.gy0 * res)
    path_xy = trajectory_m[:, :2] if len(trajectory_m) else None
    return [(f"{kind}.png", kind,
             {"elevation_m": raster.elevation_m, "cred": raster.credibility,
              "origin_xy_m": origin, "resolution_m": res, "cred_min": cfg.grid.cred_min,
              "path_xy_m": path_xy, "title": f"{kind}: {what}",
              "frame": cfg.pose.world_frame})
            for kind in ("elevation", "credibility")]


def titled_picture_jobs(raster: Any, trajectory_m: Any, cfg: Config, log_name: str,
                        duration_s: float) -> list[PictureJob]:
    """Return :func:`picture_jobs` titled with the log's name, its duration and the extent."""
    import numpy as np

    seen = np.isfinite(raster.elevation_m)
    extent = ""
    if seen.any():
        ix, iy = np.nonzero(seen)
        res = raster.resolution_m
        extent = (f", mapped {(ix.max() - ix.min() + 1) * res:.2f} x "
                  f"{(iy.max() - iy.min() + 1) * res:.2f} m")
    return picture_jobs(raster, trajectory_m, cfg, f"{log_name}, {duration_s:.0f} s{extent}")


def draw_pictures(jobs: Sequence[PictureJob]) -> list[tuple[str, bytes]]:
    """Return (file name, PNG bytes) of each job (:func:`aigtool.report.png.map_png`)."""
    from aigtool.report.png import map_png

    return [(name, map_png(kind, **kwargs)) for name, kind, kwargs in jobs]


def _draw_in_child(jobs: Sequence[PictureJob], fd: int) -> None:
    # The forked child of draw_pictures_in_parallel: draw and send the pickled result.
    data = memoryview(pickle.dumps(draw_pictures(jobs), protocol=pickle.HIGHEST_PROTOCOL))
    while data:
        data = data[os.write(fd, data):]


def _read_all(fd: int) -> bytes:
    parts = []
    while part := os.read(fd, 1 << 16):
        parts.append(part)
    return b"".join(parts)


def _child_result(pid: int, data: bytes, jobs: Sequence[PictureJob]
                  ) -> list[tuple[str, bytes]] | None:
    """Return what the child of `pid` drew for `jobs`, or None if it failed or died."""
    try:
        _, status = os.waitpid(pid, 0)
    except ChildProcessError:  # reaped elsewhere (SIGCHLD ignored): its status is unknown
        return None
    if not os.WIFEXITED(status) or os.WEXITSTATUS(status) != 0:
        return None
    try:
        out = pickle.loads(data)
    except Exception:  # noqa: BLE001 - a half-sent result is a failed child
        return None
    names = [name for name, _, _ in jobs]
    if (not isinstance(out, list) or [n for n, _ in out] != names
            or not all(isinstance(b, bytes) for _, b in out)):
        return None
    return out


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def draw_pictures_in_parallel(jobs: Sequence[PictureJob]) -> list[tuple[str, bytes]]:
    """Return what :func:`draw_pictures` returns, the jobs after the first drawn by a fork.

    This process draws the first job while a forked child (bound to it,
    :func:`~aigtool.report.children.bind_to_parent`) draws the others and sends their bytes
    back through a pipe: the same code on the same arrays, so the same bytes. Where the child
    cannot be forked, fails or dies, this process draws its jobs too. Only a process with a
    single thread forks (``MapPictures``' worker), and only on two cores or more (the fork
    costs ~0.05-0.08 s of CPU, page copies in both processes); otherwise it draws everything.
    """
    if len(jobs) < 2 or not hasattr(os, "fork") or threading.active_count() > 1 or _cores() < 2:
        return draw_pictures(jobs)
    first, rest = jobs[:1], jobs[1:]
    r, w = os.pipe()

    def child() -> None:  # a failure is its exit code: this process then draws its jobs
        os.close(r)
        _draw_in_child(rest, w)

    try:
        pid = fork_bound(child)
    except OSError:
        os.close(r)
        os.close(w)
        return draw_pictures(jobs)
    os.close(w)
    done = False
    try:
        out = draw_pictures(first)
        data = _read_all(r)
        theirs = _child_result(pid, data, rest)
        done = True
    finally:
        os.close(r)
        if not done:  # this process failed: the child's work is of no use
            with contextlib.suppress(ProcessLookupError, ChildProcessError):
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
    return out + (theirs if theirs is not None else draw_pictures(rest))


def _quiet_worker(parent_pid: int) -> None:
    # The worker dies with the build (SIGTERM, SIGKILL): it must not hold the caller's stdout.
    bind_to_parent(parent_pid)
    # Ctrl-C reaches the whole process group: the build stops and reports it, not the worker.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from aigtool.report.png import preload

    preload()


class MapPictures:
    """The PNG maps of a build, drawn by a worker process forked when the build starts.

    Importing matplotlib (~0.5 s) and drawing the two maps (~0.25 s of CPU each) are the
    largest fixed costs of a build, and the drawing needs only the final raster: the worker
    imports matplotlib while the log is read and mapped, and draws the maps two at once (it
    forks a child for the second, :func:`draw_pictures_in_parallel`) while ``map.aig`` is
    compressed and the PLY files are written. The bytes are the same either way (the same code
    on the same arrays). Where there is no ``fork`` start method, or the worker cannot start or
    dies, the maps are drawn in this process, one after the other.
    """

    def __init__(self) -> None:
        self._pool: Any = None
        self._future: Any = None
        self._jobs: Sequence[PictureJob] = ()
        if "fork" not in multiprocessing.get_all_start_methods():
            return
        from concurrent.futures import ProcessPoolExecutor

        try:
            self._pool = ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("fork"),
                initializer=_quiet_worker, initargs=(os.getpid(),))
            self._pool.submit(int)  # starts the worker (and its import of matplotlib) now
        except (OSError, AssertionError):
            # AssertionError: a daemonic process (a Dask worker by default) may not have
            # children; the maps are then drawn in this process.
            self.close()

    def draw(self, jobs: Sequence[PictureJob]) -> None:
        """Start drawing `jobs` (in the worker if there is one)."""
        self._jobs = jobs
        if self._pool is not None:
            from concurrent.futures.process import BrokenProcessPool

            try:
                self._future = self._pool.submit(draw_pictures_in_parallel, jobs)
            except (BrokenProcessPool, RuntimeError):
                self._future = None

    def result(self) -> list[tuple[str, bytes]]:
        """Return (file name, PNG bytes) of the jobs of :meth:`draw`; errors are re-raised."""
        if self._future is not None:
            from concurrent.futures.process import BrokenProcessPool

            try:
                out: list[tuple[str, bytes]] = self._future.result()
                return out
            except BrokenProcessPool:
                pass
        return draw_pictures(self._jobs)

    def close(self) -> None:
        """Stop the worker (it ends once it has nothing left to do)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
