"""aigtool: the advanced inference grid (AIG) of LAURON III, from logs to maps and footholds.

The Python API (docs/python-api.md): ``aigtool.open_build(path)`` reads a build,
``aigtool.build(log, config=...)`` runs one. They are imported on first use, so ``import aigtool``
costs nothing more than this file.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_API = ("open_build", "Build", "MapGeometry")


def __getattr__(name: str) -> Any:
    # The API lives above this package's base layer (tests/test_layers.py); it is imported by
    # name on first use, never when aigtool is imported.
    if name in _API:
        return getattr(importlib.import_module("aigtool.api"), name)
    if name == "build":
        # The module aigtool.build, which is callable: aigtool.build(log, config=...).
        return importlib.import_module("aigtool.build")
    raise AttributeError(f"module 'aigtool' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API, "build"])
