"""Write records as a log: MCAP, rosbag2, ROS 1 bag or serial capture (:func:`write_log`).

Each format's writer lives beside its reader in this package. The simulator writes its logs
with these; every format reads back with aigtool's readers and with the reference libraries
(rosbags, mcap + mcap_ros2, the serial codec) to the same values.

- ``mcap``: a plain MCAP file (:mod:`aigtool.ingest.mcap_writer`).
- ``ros2``: a rosbag2 folder with mcap storage (:mod:`aigtool.ingest.rosbag2_writer`).
- ``ros1``: a ROS 1 bag v2.0 with lz4 chunks (:mod:`aigtool.ingest.rosbag1_writer`).
- ``serial``: the bytes of :func:`aigtool.ingest.serial.encode_records`
  (:func:`aigtool.ingest.serialcap.write_capture`).

Topics come from ``cfg.topics``, frame ids from the records (a foot's wrench frame is
``{leg}_foot``); header.stamp and log time are both the record's ``t_ns``. The messages of the
high-rate types are serialised by hand (:func:`aigtool.ingest.ros.encode.encode_records`).
Output bytes depend only on the records, the config and the library versions: no wall clock,
host name or random id is written (the MCAP header names aigtool's version as the writer).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from aigtool.config import Config
from aigtool.errors import OutputError
from aigtool.ingest.mcap_writer import write_mcap
from aigtool.ingest.records import Record
from aigtool.ingest.rosbag1_writer import write_ros1
from aigtool.ingest.rosbag2_writer import write_ros2
from aigtool.ingest.serialcap import write_capture

FORMATS: tuple[str, ...] = ("mcap", "ros2", "ros1", "serial")


def in_time_order(records: Sequence[Record]) -> list[Record]:
    """Return `records` in time order: unchanged if they are, else stably sorted by ``t_ns``."""
    recs = list(records)
    for i in range(1, len(recs)):
        if recs[i].t_ns < recs[i - 1].t_ns:
            # Stable: records of one time keep their order (a range's head angles stay first).
            return sorted(recs, key=lambda r: r.t_ns)
    return recs


_WRITERS: dict[str, Callable[[list[Record], Path, Config], None]] = {
    "mcap": write_mcap,
    "ros2": write_ros2,
    "ros1": lambda recs, path, cfg: write_ros1(recs, path, cfg, "lz4"),
    "serial": write_capture,
}


def write_log(records: Iterable[Record], path: str | Path, fmt: str, *, cfg: Config,
              compression: str | None = None) -> Path:
    """Write `records` as a log of format `fmt` at `path`; return the path written.

    Parameters
    ----------
    records : iterable of Record
        In time order (records out of order are stably sorted by ``t_ns``).
    path : str or Path
        The file (``mcap``, ``ros1``, ``serial``) or folder (``ros2``) to create; it must not
        exist.
    fmt : str
        ``mcap``, ``ros2``, ``ros1`` or ``serial``.
    cfg : Config
        Topic names (``cfg.topics``).
    compression : str, optional
        ROS 1 only: ``lz4`` (default) or ``bz2``.

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    OutputError
        `path` exists, or cannot be written (nothing partial is left behind).
    ValueError
        Unknown `fmt` or `compression`, or records the format cannot carry in that order (the
        serial codec's grouping rules).

    Notes
    -----
    ROS formats skip ScanRequest records (a host-to-robot command has no standard message);
    the serial format skips Transform, Odometry, LaserScan and PointCloud records.
    """
    if fmt not in _WRITERS:
        raise ValueError(f"write_log: unknown format {fmt!r}; expected one of "
                         f"{', '.join(FORMATS)}")
    if compression is not None and (fmt != "ros1" or compression not in ("lz4", "bz2")):
        raise ValueError(f"write_log: compression {compression!r} is not an option of format "
                         f"{fmt!r} (ros1 takes lz4 or bz2)")
    p = Path(path)
    if p.exists() or p.is_symlink():
        raise OutputError(f"{p}: exists already; not overwriting it")
    recs = in_time_order(list(records))
    try:
        if fmt == "ros1" and compression is not None:
            write_ros1(recs, p, cfg, compression)
        else:
            _WRITERS[fmt](recs, p, cfg)
    except BaseException as exc:
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        elif p.exists():
            p.unlink()
        if isinstance(exc, OSError):
            raise OutputError(f"{p}: cannot write: {exc.strerror or exc}") from None
        if type(exc).__name__ == "WriterError":
            raise OutputError(f"{p}: cannot write: {exc}") from None
        raise
    return p
