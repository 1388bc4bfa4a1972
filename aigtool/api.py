"""The Python API: ``aigtool.open_build(path)`` and ``aigtool.build(log, config=...)``.

For people who script (docs/python-api.md): a build's maps as named numpy arrays with their
geometry and metadata, its foothold decisions as a pandas DataFrame and its summary
(:func:`aigtool.report.openbuild.open_build`); and a build run from Python by the same code as
``aigtool build`` (:func:`aigtool.build.python_build`). The package reaches both lazily, so
``import aigtool`` stays cheap.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

from aigtool.report.openbuild import Build, MapGeometry, open_build

if TYPE_CHECKING:  # pragma: no cover
    from aigtool.config import Config

__all__ = ["Build", "MapGeometry", "build", "open_build"]


def build(log: str | os.PathLike[str], config: Config | str | os.PathLike[str] | None = None,
          **kwargs: Any) -> Build:
    """Return the build of `log` after running it (:func:`aigtool.build.python_build`).

    Examples
    --------
    >>> import aigtool
    >>> b = aigtool.build("sample_logs/outdoor/outdoor.mcap", out="/tmp/outdoor",
    ...                   force=True)                         # doctest: +SKIP
    """
    from aigtool.build import python_build

    return python_build(log, config, **kwargs)
