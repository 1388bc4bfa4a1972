"""Atomic output handling and the `.aig` map-file wrappers.

Nothing that already exists is replaced without ``force``, and nothing half-written is ever left
at the final path: files go through a temporary sibling and :func:`os.replace`, directories are
built in a temporary sibling directory and renamed into place only when complete.
"""

from __future__ import annotations

import contextlib
import contextvars
import itertools
import os
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.errors import MapFileError, OutputError
from aigtool.grid.mapfile import decode_map, encode_map

_counter = itertools.count()

# The inputs of the running command (docs/pipeline.md, "Outputs never replace inputs"): no
# output replaces one of them, nor a directory that holds one.
_inputs: contextvars.ContextVar[tuple[Path, ...]] = contextvars.ContextVar("aigtool_inputs",
                                                                          default=())


def _absolute(path: str | os.PathLike[str]) -> list[Path]:
    # Both spellings: the path as given (made absolute) and with its symbolic links resolved.
    given = Path(os.path.abspath(path))
    try:
        real = Path(os.path.realpath(path))
    except (OSError, ValueError):
        return [given]
    return [given] if real == given else [given, real]


@contextlib.contextmanager
def protected_inputs(*paths: str | os.PathLike[str] | None) -> Iterator[None]:
    """Within the block, refuse every output that would replace one of `paths`.

    Parameters
    ----------
    *paths : path or None
        The files and directories the command reads (``None`` entries are ignored). Blocks nest;
        the inner one adds to the outer one's paths.

    Examples
    --------
    >>> with protected_inputs("log.mcap"):
    ...     check_replaceable("log.mcap", directory=False)
    Traceback (most recent call last):
    ...
    aigtool.errors.OutputError: log.mcap: refusing to overwrite an input of this command
    """
    extra = tuple(a for p in paths if p is not None for a in _absolute(p))
    token = _inputs.set(_inputs.get() + extra)
    try:
        yield
    finally:
        _inputs.reset(token)


def check_replaceable(final: str | os.PathLike[str], *, directory: bool,
                      working_dir: bool = True) -> None:
    """Raise OutputError when writing `final` could destroy an input or the working directory.

    A directory output (`directory` true) is refused when it is, or lies above, an input of
    the command or (with `working_dir`) the current working directory: replacing it would
    delete them. A file output is refused when it is an input. See :func:`protected_inputs`.
    """
    targets = _absolute(final)
    for inp in _inputs.get():
        for t in targets:
            if inp == t and not directory:
                raise OutputError(f"{final}: refusing to overwrite an input of this command")
            if directory and (inp == t or t in inp.parents):
                raise OutputError(f"{final}: refusing to replace this directory: it holds the "
                                  f"input {inp}")
    if directory and working_dir:
        try:
            cwd = Path(os.getcwd())
        except OSError:
            return
        for t in targets:
            if cwd == t or t in cwd.parents:
                raise OutputError(f"{final}: refusing to replace this directory: it holds the "
                                  f"working directory")


def _sibling(final: Path, tag: str) -> Iterator[Path]:
    # Hidden, in the same directory (a rename stays on one file system), unique per process and
    # call. Names need no randomness: O_EXCL / mkdir refuse a name that is taken and we try on.
    pid = os.getpid()
    while True:
        yield final.with_name(f".{final.name}.{tag}-{pid}-{next(_counter)}")


def _make_parent(final: Path) -> None:
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{final.parent}: cannot create output directory: "
                          f"{exc.strerror or exc}") from None


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def _exists(path: Path) -> bool:
    return path.exists() or path.is_symlink()


@contextlib.contextmanager
def atomic_output_dir(final: str | os.PathLike[str], force: bool) -> Iterator[Path]:
    """Yield a fresh temporary directory that becomes `final` when the block succeeds.

    Parameters
    ----------
    final : path
        The output directory to create. Missing parent directories are created.
    force : bool
        Replace an existing `final`. The old one is removed only after the new one is complete.

    Yields
    ------
    pathlib.Path
        An empty directory beside `final` (same file system); write every output into it.

    Raises
    ------
    OutputError
        `final` exists and `force` is false (checked before the block runs and again at the
        rename), or the directory cannot be created or renamed.

    Notes
    -----
    If the block raises (KeyboardInterrupt included), the temporary directory is removed, `final`
    is not touched, and the exception propagates.
    """
    final = Path(final)
    if _exists(final) and not force:
        raise OutputError(f"{final} exists; use --force to overwrite")
    check_replaceable(final, directory=True)
    _make_parent(final)
    tmp = None
    for candidate in _sibling(final, "tmp"):
        try:
            # Mode 0o777 filtered by the umask, like any directory the user makes; mkdtemp's
            # 0o700 would survive the rename and surprise the user.
            candidate.mkdir(mode=0o777)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"{final.parent}: cannot create a directory beside {final.name}: "
                              f"{exc.strerror or exc}") from None
        tmp = candidate
        break
    assert tmp is not None
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        _commit_dir(tmp, final, force)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _commit_dir(tmp: Path, final: Path, force: bool) -> None:
    if not _exists(final):
        try:
            # os.rename onto an existing empty directory would succeed on POSIX; the check above
            # plus this rename is the best a portable library can do against a race.
            os.rename(tmp, final)
            return
        except OSError as exc:
            if not _exists(final):
                raise OutputError(f"{final}: cannot move the finished output into place: "
                                  f"{exc.strerror or exc}") from None
    if not force:
        raise OutputError(f"{final} exists; use --force to overwrite")
    check_replaceable(final, directory=True)
    old = next(p for p in _sibling(final, "old") if not _exists(p))
    try:
        os.rename(final, old)
    except OSError as exc:
        raise OutputError(f"{final}: cannot move the old output aside to replace it: "
                          f"{exc.strerror or exc}") from None
    try:
        os.rename(tmp, final)
    except OSError as exc:
        # Put the old output back so that a failed replace loses nothing.
        with contextlib.suppress(OSError):
            os.rename(old, final)
        raise OutputError(f"{final}: cannot move the finished output into place: "
                          f"{exc.strerror or exc}") from None
    _remove(old)


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes, force: bool) -> Path:
    """Return `path` after writing `data` to it through a temporary sibling file.

    Parameters
    ----------
    path : path
        The file to write. Missing parent directories are created.
    data : bytes
        The complete contents (any bytes-like object).
    force : bool
        Replace an existing file at `path`.

    Returns
    -------
    pathlib.Path
        `path` as a Path.

    Raises
    ------
    OutputError
        `path` exists and `force` is false, `path` is a directory, or writing fails. On any
        failure the temporary file is removed and `path` is untouched.
    """
    path = Path(path)
    if _exists(path) and not force:
        raise OutputError(f"{path} exists; use --force to overwrite")
    if path.is_dir():
        raise OutputError(f"{path} is a directory, expected a file path")
    check_replaceable(path, directory=False)
    _make_parent(path)
    for tmp in _sibling(path, "tmp"):
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0),
                         0o666)
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"{path}: cannot create a file beside it: "
                              f"{exc.strerror or exc}") from None
        break
    try:
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                # Data on disk before the rename, so a crash leaves the old file or the new one.
                os.fsync(fh.fileno())
            _commit_file(tmp, path, force)
        except OSError as exc:
            raise OutputError(f"{path}: cannot write: {exc.strerror or exc}") from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return path


def _commit_file(tmp: Path, path: Path, force: bool) -> None:
    if force:
        os.replace(tmp, path)
        return
    try:
        # A hard link refuses an existing target atomically: no clobbering even in a race.
        os.link(tmp, path)
    except FileExistsError:
        raise OutputError(f"{path} exists; use --force to overwrite") from None
    except OSError:
        # File systems without hard links (FAT, some network mounts).
        if _exists(path):
            raise OutputError(f"{path} exists; use --force to overwrite") from None
        os.replace(tmp, path)


def save_map(path: str | os.PathLike[str], layers: Mapping[str, npt.ArrayLike],
             meta: Mapping[str, Any], force: bool) -> Path:
    """Return `path` after writing `layers` and `meta` to it as an `.aig` map file.

    Parameters
    ----------
    path : path
        The map file to write (conventionally ``*.aig``).
    layers, meta
        As for :func:`aigtool.grid.mapfile.encode_map`.
    force : bool
        Replace an existing file.

    Raises
    ------
    OutputError
        See :func:`write_bytes_atomic`.
    """
    return write_bytes_atomic(path, encode_map(layers, meta), force)


def load_map(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Return the ``(layers, meta)`` stored in the `.aig` map file at `path`.

    Raises
    ------
    MapFileError
        The file is missing, unreadable, not a map file, truncated, corrupt or of a newer
        format version; the message names the file and the place.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise MapFileError(f"{path}: no such map file") from None
    except IsADirectoryError:
        raise MapFileError(f"{path}: is a directory, expected a map file (.aig)") from None
    except OSError as exc:
        raise MapFileError(f"{path}: cannot read map file: {exc.strerror or exc}") from None
    return decode_map(data, str(path))
