"""Numba's start-up made cheaper: scipy's BLAS and LAPACK tables loaded without scipy.linalg.

The first call of a compiled kernel in a process, even one loaded from numba's cache, makes
numba load the implementations of its CPU target, and ``numba.np.arraymath`` then checks for a
BLAS with ``import scipy.linalg.cython_blas``; a kernel that calls ``np.linalg`` (the leg
odometry's SVD) fetches its LAPACK functions from ``scipy.linalg.cython_lapack`` when it first
runs. Python imports a package before its submodule, so each of these imports the whole of
``scipy.linalg`` (its ``__init__`` pulls in most of scipy's linear algebra and sparse tools):
0.3 s on a quiet machine, about 1 s on a loaded one, of every build (docs/performance.md,
"Whole-process targets"). The two extension modules themselves load in about 0.03 s and need
nothing of ``scipy.linalg``: :func:`start_numba` loads them under their own names, so numba's
imports find them and the package is never imported. Numba then uses the very same modules and
function pointers as before, so compiled code and results are unchanged; a later ``import
scipy.linalg`` (the metrics do one) works as usual.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
import threading
from pathlib import Path

_TABLES = ("cython_blas", "cython_lapack")
_started = False
_lock = threading.Lock()  # two pipelines made at once in two threads load the tables once


def start_numba() -> None:
    """Load scipy's BLAS and LAPACK tables for numba without scipy.linalg (once); return None.

    Does nothing when scipy.linalg is already imported (nothing left to save) or when scipy's
    files are not where they are expected (then numba imports them as it always did).
    """
    global _started
    with _lock:
        if not _started:
            _load_tables()
            _started = True


def _load_tables() -> None:
    if "scipy.linalg" in sys.modules:
        return
    try:
        import scipy
    except ImportError:  # pragma: no cover - numba without scipy has no BLAS either
        return
    folder = Path(scipy.__file__).parent / "linalg"
    for table in _TABLES:
        name = f"scipy.linalg.{table}"
        if name in sys.modules:
            continue
        found = [folder / f"{table}{s}" for s in importlib.machinery.EXTENSION_SUFFIXES]
        path = next((p for p in found if p.is_file()), None)
        spec = importlib.util.spec_from_file_location(name, path) if path else None
        if spec is None or spec.loader is None:
            return
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except Exception:  # pragma: no cover - leave it to numba's own import
            del sys.modules[name]
            return
