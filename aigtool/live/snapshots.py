"""Map snapshots of a live session, written by a forked child process.

A snapshot is the map and its two pictures as ``build`` writes them (``map.aig``,
``elevation.png``, ``credibility.png``), renamed into the output directory when complete.
"""

from __future__ import annotations

import os
from pathlib import Path

from aigtool.config import Config
from aigtool.pipeline import Pipeline
from aigtool.report.children import fork_bound, parent_alive

__all__ = ["Snapshots"]


class Snapshots:
    """Writes map snapshots from a forked child process, so the session does not wait for them.

    ``fork`` gives the child a copy-on-write image of the map as it stands, at the cost of
    copying the page tables (a few milliseconds) instead of copying and packing the ~100 MB
    base map in the session's thread; the child packs, compresses and draws, renames the files
    into place and exits. A snapshot due while the previous one is still being written is
    skipped (counted).
    """

    def __init__(self, out_dir: Path, cfg: Config) -> None:
        self.out_dir = out_dir
        self.cfg = cfg
        self.written = 0
        self.skipped = 0
        self.failed = 0
        self._pid: int | None = None

    @property
    def busy(self) -> bool:
        """Return whether a snapshot is still being written (and reap one that is done)."""
        if self._pid is None:
            return False
        pid, status = os.waitpid(self._pid, os.WNOHANG)
        if pid == 0:
            return True
        self._reap(status)
        return False

    def _reap(self, status: int) -> None:
        if os.waitstatus_to_exitcode(status) == 0:
            self.written += 1
        else:
            self.failed += 1
        self._pid = None

    def start(self, pipe: Pipeline, prov: dict[str, str]) -> None:
        """Start writing a snapshot of `pipe`'s map, or skip it (counted) while one is busy."""
        if self.busy:
            self.skipped += 1
            return
        if not hasattr(os, "fork"):
            self._write(pipe, prov)
            self.written += 1
            return
        # the child dies with the session (docs/live.md), and leaves without running any of
        # the session's exits
        parent = os.getpid()
        self._pid = fork_bound(lambda: self._write(pipe, prov, parent))

    def _write(self, pipe: Pipeline, prov: dict[str, str], parent: int | None = None) -> None:
        from aigtool.build import map_layers
        from aigtool.grid.globalmap import combined_raster
        from aigtool.report.files import save_map
        from aigtool.report.pictures import draw_pictures, picture_jobs

        tmp = self.out_dir / f".snapshot-{os.getpid()}.tmp"
        tmp.mkdir(exist_ok=True)
        layers, meta = map_layers(pipe, prov)
        save_map(tmp / "map.aig", layers, meta, force=True)
        raster = combined_raster(pipe.global_map, pipe.base_map)
        _, traj = pipe.trajectory
        for name, data in draw_pictures(picture_jobs(raster, traj, self.cfg,
                                                     f"{pipe.records_seen} records (live)")):
            (tmp / name).write_bytes(data)
        if parent is not None and not parent_alive(parent):
            return  # the session is gone: its directory is no longer ours to write into
        for name in ("map.aig", "elevation.png", "credibility.png"):
            os.replace(tmp / name, self.out_dir / name)
        tmp.rmdir()

    def wait(self) -> None:
        """Wait for the snapshot being written, if any."""
        if self._pid is not None:
            _, status = os.waitpid(self._pid, 0)
            self._reap(status)
