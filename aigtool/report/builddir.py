"""A build directory: the files ``aigtool build`` writes, where they are, and how to find one.

The commands that read a build (``footholds``, ``metrics``, ``diff`` of a directory) find it
through :class:`BuildDir`: the directory given, or the latest build remembered in
``aigtool-out/latest``. The file names are the ones of the export registry
(:mod:`aigtool.report.exports`, docs/pipeline.md "Outputs of aigtool build").
"""

from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aigtool.errors import BuildDirError

__all__ = ["CREDIBILITY_PNG", "DECISIONS_CSV", "ELEVATION_PLY", "ELEVATION_PNG", "FOOTHOLDS_AIG",
           "LATEST_FILE", "MAP_AIG", "MAP_PLY", "PATH_CSV", "PYRAMID_AIG", "SUMMARY_JSON",
           "TIMING_JSON", "BuildDir", "ReplayInputs"]

MAP_AIG = "map.aig"
ELEVATION_PNG = "elevation.png"
CREDIBILITY_PNG = "credibility.png"
MAP_PLY = "map.ply"
ELEVATION_PLY = "elevation.ply"
DECISIONS_CSV = "decisions.csv"
FOOTHOLDS_AIG = "footholds.aig"
PYRAMID_AIG = "pyramid.aig"
PATH_CSV = "path.csv"
SUMMARY_JSON = "summary.json"
TIMING_JSON = "timing.json"

LATEST_FILE = Path("aigtool-out") / "latest"
"""Where the directory of the latest build is remembered (relative to the working directory)."""


@dataclass(frozen=True)
class ReplayInputs:
    """What a build was made from, as far as its directory tells: enough to replay it.

    Attributes
    ----------
    log_path : Path
        The log (``summary.json`` ``log.path``, as the build was given it); it exists.
    provenance : dict of str to str
        The hashes of the log, the config and the rules the build used, and the tool version
        (:func:`aigtool.report.provenance.provenance`). The build keeps no copy of its config:
        a replay takes the config it is given (``--config``), and ``config_sha256`` tells
        whether it is the build's.
    """

    log_path: Path
    provenance: dict[str, str]


class BuildDir:
    """The output directory of one ``aigtool build`` (or ``aigtool live``).

    Parameters
    ----------
    path : path
        The directory; nothing is checked until a method needs it (:meth:`find` checks).

    Examples
    --------
    >>> b = BuildDir("aigtool-out/parcours")
    >>> b.map_path.as_posix()
    'aigtool-out/parcours/map.aig'
    >>> b.file("timing.json").name
    'timing.json'
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"BuildDir({str(self.path)!r})"

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    # ------------------------------------------------------------ finding one

    @classmethod
    def latest(cls) -> BuildDir | None:
        """Return the latest build remembered in :data:`LATEST_FILE`, or None when there is none."""
        try:
            text = LATEST_FILE.read_text().strip()
        except OSError:
            return None
        return cls(text) if text else None

    @classmethod
    def find(cls, path: str | os.PathLike[str] | None) -> BuildDir:
        """Return the build at `path`, or the latest build when `path` is None.

        Raises
        ------
        BuildDirError
            `path` is None and no build is remembered, or the directory does not exist.
        """
        if path is None:
            found = cls.latest()
            if found is None:
                raise BuildDirError("no build given and no latest build (aigtool-out/latest); "
                                    "run `aigtool build LOG` or pass --build DIR")
        else:
            found = cls(path)
        if not found.path.is_dir():
            raise BuildDirError(f"{found.path}: no such build directory")
        return found

    def remember_as_latest(self) -> str | None:
        """Return None once this directory is recorded in :data:`LATEST_FILE`, else why not.

        Recording "latest" is a convenience for the commands that take no build: a failure
        (a read-only working directory, a path that is not UTF-8) is returned as one line for
        a warning, never raised, and leaves no ``latest.tmp`` behind.
        """
        tmp = LATEST_FILE.with_suffix(".tmp")
        try:
            text = (str(self.path.resolve()) + "\n").encode("utf-8")
        except UnicodeError:
            return (f"{LATEST_FILE}: not updated: the path {os.fsdecode(self.path)!r} is not "
                    "UTF-8")
        try:
            LATEST_FILE.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_bytes(text)
            tmp.replace(LATEST_FILE)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink(missing_ok=True)
            return f"{LATEST_FILE}: not updated: {exc.strerror or exc}"
        return None

    # ------------------------------------------------------------ its files

    def file(self, name: str) -> Path:
        """Return the path of the build's file `name` (an export's name, e.g. ``"map.aig"``)."""
        return self.path / name

    def has(self, name: str) -> bool:
        """Return whether the build holds the file `name`."""
        return self.file(name).is_file()

    @property
    def map_path(self) -> Path:
        """Return the path of ``map.aig``."""
        return self.file(MAP_AIG)

    @property
    def decisions_path(self) -> Path:
        """Return the path of ``decisions.csv``."""
        return self.file(DECISIONS_CSV)

    @property
    def footholds_path(self) -> Path:
        """Return the path of ``footholds.aig``."""
        return self.file(FOOTHOLDS_AIG)

    @property
    def path_csv(self) -> Path:
        """Return the path of ``path.csv`` (the body path; builds before it have none)."""
        return self.file(PATH_CSV)

    @property
    def summary_path(self) -> Path:
        """Return the path of ``summary.json``."""
        return self.file(SUMMARY_JSON)

    @property
    def timing_path(self) -> Path:
        """Return the path of ``timing.json``."""
        return self.file(TIMING_JSON)

    def require_summary(self) -> BuildDir:
        """Return self when the directory holds ``summary.json``.

        Raises
        ------
        BuildDirError
            It does not: then it is no build directory.
        """
        if not self.has(SUMMARY_JSON):
            raise BuildDirError(f"{self.path}: not a build directory (no {SUMMARY_JSON})")
        return self

    def summary(self) -> dict[str, Any]:
        """Return the content of ``summary.json`` (a JSON object with ``"log"."path"``).

        Raises
        ------
        BuildDirError
            The file cannot be read, is no JSON, or lacks a string ``"log"."path"``.
        """
        path = self.summary_path
        try:
            obj = json.loads(path.read_text(encoding="utf-8"))
            log_path = obj["log"]["path"]
            if not isinstance(log_path, str):
                raise TypeError("log.path is not a string")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise BuildDirError(f"{path}: expected JSON with \"log\".\"path\": {exc}") from None
        return dict(obj)

    def summary_if_any(self) -> dict[str, Any] | None:
        """Return ``summary.json`` as a dict, None when it is absent or unreadable."""
        try:
            summary = json.loads(self.summary_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return summary if isinstance(summary, dict) else None

    def pose_source(self) -> str | None:
        """Return the build's pose source (``summary.json``), None when it cannot be read."""
        summary = self.summary_if_any()
        value = summary.get("pose_source") if summary is not None else None
        return value if isinstance(value, str) else None

    def timing(self) -> dict[str, Any] | None:
        """Return ``timing.json`` (wall time, real-time factor); None when absent or unreadable."""
        try:
            obj = json.loads(self.timing_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        return obj if isinstance(obj, dict) else None

    def replay_inputs(self) -> ReplayInputs:
        """Return what replaying the build needs: its log (which must exist) and provenance.

        Raises
        ------
        BuildDirError
            ``summary.json`` is unreadable, or the log it names does not exist (neither the
            path as given, relative to the directory the build was made in, nor
            ``log.absolute_path``).
        """
        summary = self.summary()
        log = summary["log"]
        log_path = Path(log["path"])
        # The path as given (relative to where the build ran), else the absolute one beside it.
        absolute = log.get("absolute_path")
        if not log_path.exists() and absolute and Path(absolute).exists():
            log_path = Path(absolute)
        if not log_path.exists():
            raise BuildDirError(f"{self.summary_path}: the build's log {log_path} "
                                "(\"log\".\"path\") does not exist; run from the directory the "
                                "build was made in")
        prov = summary.get("provenance")
        return ReplayInputs(log_path, dict(prov) if isinstance(prov, dict) else {})
