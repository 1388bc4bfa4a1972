"""What made an output: hashes of the input log, the config and the rules, and the tool version.

Every output aigtool writes records this dict (the `.aig` meta, the JSON tables, the HTML
report), so a result can be traced to its inputs. It holds no time and no host name: the same
inputs give the same dict, and so the same output bytes.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import aigtool
from aigtool.config import Config
from aigtool.errors import IngestError

_CHUNK_NBYTES = 1 << 20

# Files of a ROS 2 bag folder that hold its content. Others (sqlite -shm/-wal side files, notes
# a user dropped in) are left out so that they do not change the hash.
_BAG_STORAGE_SUFFIXES = (".db3", ".mcap", ".db3.zstd", ".mcap.zstd")
_BAG_METADATA = "metadata.yaml"


def _update_from_file(sha: Any, path: Path) -> None:
    with path.open("rb") as fh:
        while chunk := fh.read(_CHUNK_NBYTES):
            sha.update(chunk)


def bag_folder_files(folder: str | os.PathLike[str]) -> list[Path]:
    """Return the files of a ROS 2 bag folder that :func:`sha256_file` hashes, in hash order.

    These are ``metadata.yaml`` and the storage files (``*.db3``, ``*.mcap``, optionally
    ``.zstd``-compressed) directly inside `folder`, sorted by name (code-point order). A folder
    whose metadata.yaml was never written (a recorder that died) is hashed by its storage files
    alone, as the reader accepts it (docs/formats.md).

    Raises
    ------
    IngestError
        `folder` holds neither ``metadata.yaml`` nor a storage file.
    """
    folder = Path(folder)
    files = [p for p in folder.iterdir()
             if p.is_file() and (p.name == _BAG_METADATA or p.name.endswith(_BAG_STORAGE_SUFFIXES))]
    if not files:
        raise IngestError(f"{folder}: a directory without {_BAG_METADATA} or storage files, "
                          "expected a ROS 2 bag folder or a log file")
    return sorted(files, key=lambda p: p.name)


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Return the hex SHA-256 of a log file, or of a ROS 2 bag folder's content.

    Parameters
    ----------
    path : path
        A file: the digest is that of its bytes (what ``sha256sum`` prints). A ROS 2 bag folder:
        the digest of, for each file of :func:`bag_folder_files` in sorted order, its name
        (UTF-8), a zero byte, its size as uint64 little-endian, and its bytes; so a renamed or
        re-split file changes the digest. Files are read in 1 MiB chunks.

    Raises
    ------
    IngestError
        The path does not exist, cannot be read, or is a folder without a bag's files.
    """
    path = Path(path)
    sha = hashlib.sha256()
    try:
        if path.is_dir():
            for member in bag_folder_files(path):
                sha.update(member.name.encode("utf-8") + b"\0")
                sha.update(member.stat().st_size.to_bytes(8, "little"))
                _update_from_file(sha, member)
        else:
            _update_from_file(sha, path)
    except FileNotFoundError as exc:
        raise IngestError(f"{exc.filename or path}: no such file") from None
    except OSError as exc:
        raise IngestError(f"{exc.filename or path}: cannot read: {exc.strerror or exc}") from None
    return sha.hexdigest()


def rules_sha256(rules: Any) -> str:
    """Return the hex SHA-256 of the fuzzy rules, given as a RuleSet, the file's bytes or its path.

    Parameters
    ----------
    rules : RuleSet, bytes or path
        An object with a ``sha256`` attribute holding a hex digest (``aigtool.grid.fuzzy.RuleSet``:
        the SHA-256 of the rules text), the rules file's bytes, or an ``os.PathLike`` to it. For a
        file read without newline translation all three give the same digest. A ``str`` is refused
        as ambiguous (rules text, file name or digest?).

    Raises
    ------
    TypeError
        `rules` is none of these.
    IngestError
        The rules file cannot be read.

    Examples
    --------
    >>> rules_sha256(b"")
    'e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855'
    """
    if isinstance(rules, (bytes, bytearray, memoryview)):
        return hashlib.sha256(rules).hexdigest()
    if isinstance(rules, os.PathLike):
        return sha256_file(rules)
    digest = getattr(rules, "sha256", None)
    if callable(digest):
        digest = digest()
    if isinstance(digest, str) and len(digest) == 64 and not isinstance(rules, str):
        return digest
    raise TypeError(f"rules must be a RuleSet, the rules file's bytes or a Path to it, got "
                    f"{type(rules).__name__}")


def provenance(input_path: str | os.PathLike[str], config: Config,
               rules: Any) -> dict[str, str]:
    """Return the provenance dict of an output: input, config and rules hashes, tool version.

    Parameters
    ----------
    input_path : path
        The log the output was made from (file or ROS 2 bag folder), hashed by
        :func:`sha256_file`.
    config : Config
        The configuration used; its :meth:`Config.sha256`.
    rules : RuleSet, bytes or path
        The fuzzy rules used (see :func:`rules_sha256`).

    Returns
    -------
    dict of str to str
        ``{"config_sha256", "input_sha256", "rules_sha256", "tool_version"}`` (hex digests and
        ``aigtool.__version__``). Key order is sorted; no time, no host name.
    """
    return provenance_of_digest(sha256_file(input_path), config, rules)


def provenance_of_digest(input_sha256: str, config: Config, rules: Any) -> dict[str, str]:
    """Return :func:`provenance` for an input known by its SHA-256 (a stream being received)."""
    return {
        "config_sha256": config.sha256(),
        "input_sha256": input_sha256,
        "rules_sha256": rules_sha256(rules),
        "tool_version": aigtool.__version__,
    }
