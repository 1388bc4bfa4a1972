"""numba on demand: kernels compiled on first use, and numba's first call without scipy.linalg.

**Lazy kernels.** Importing numba costs 0.4-0.6 s of every process that imports it, and a
command that imports the grid does not always run a compiled kernel (``aigtool info``'s dry run
of the pipeline only counts). The kernel modules therefore import this module under numba's
name (``from aigtool import jit as numba``), so that their ``@numba.njit(...)`` lines call
:func:`njit`, which returns a :class:`LazyKernel`: the Python function and numba's options, and
no numba. The first call of a lazy kernel (or the first look at a dispatcher's attribute, or
numba typing one as a global of a kernel it compiles) imports numba and makes the dispatcher of
every lazy kernel made so far, with the very options of the decorator, in the order they were
made; each dispatcher then also takes its lazy kernel's place in the globals of the aigtool
modules, so that Python calls it directly. A kernel made after that gets its dispatcher at
once. A few of numba's own names (``numba.prange``, ``numba.types``, ...) are reached through
this module too, importing numba then. numba types a lazy kernel as its dispatcher
(``_numba_type_``) and reads its options and Python function through it when it inlines one,
so it compiles the same code from the same Python functions; the cache files are the same
ones (numba keys them on the Python function's file, name and line). docs/performance.md,
"Whole-process targets".

**scipy.linalg.** The first call of a compiled kernel in a process, even one loaded from
numba's cache, makes numba load the implementations of its CPU target, and
``numba.np.arraymath`` then checks for a BLAS with ``import scipy.linalg.cython_blas``; a kernel
that calls ``np.linalg`` (the leg odometry's SVD) fetches its LAPACK functions from
``scipy.linalg.cython_lapack`` when it first runs. Python imports a package before its
submodule, so each of these imports the whole of ``scipy.linalg`` (its ``__init__`` pulls in
most of scipy's linear algebra and sparse tools): 0.3 s on a quiet machine, about 1 s on a
loaded one, of every build. The two extension modules themselves load in about 0.03 s and need
nothing of ``scipy.linalg``: :func:`start_numba` loads them under their own names, so numba's
imports find them and the package is never imported. Numba then uses the very same modules and
function pointers as before, so compiled code and results are unchanged; a later ``import
scipy.linalg`` (the metrics do one) works as usual. The lazy kernels load them before they
import numba.
"""

from __future__ import annotations

import functools
import importlib
import importlib.machinery
import importlib.util
import sys
import threading
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["LazyKernel", "njit", "numba_loaded", "start_numba"]

_TABLES = ("cython_blas", "cython_lapack")
_started = False
# One lock for the tables and the dispatchers: two pipelines made at once in two threads (or a
# live session's reader thread) load the tables once and make each dispatcher once.
_lock = threading.RLock()
_pending: list[LazyKernel] = []  # lazy kernels without a dispatcher yet, in the order made
_numba: Any = None  # the numba module, once a kernel needed it


def numba_loaded() -> bool:
    """Return whether the lazy kernels have imported numba (and made their dispatchers)."""
    return _numba is not None


def njit(*args: Any, **options: Any) -> Any:
    """Return a lazy kernel of the function (``@njit`` or ``@njit(**numba_options)``).

    The options are numba's (``cache``, ``nogil``, ``inline``, ...), handed to ``numba.njit``
    unchanged when the dispatcher is made. Once numba is loaded, returns numba's dispatcher
    itself.
    """
    if args and callable(args[0]) and len(args) == 1 and not options:
        return _kernel(args[0], None)
    if args:
        raise TypeError("njit takes numba's keyword options only")
    return lambda func: _kernel(func, options)


def _kernel(func: Callable[..., Any], options: dict[str, Any] | None) -> Any:
    with _lock:
        if _numba is not None:
            return _make_dispatcher(func, options)
        lazy = LazyKernel(func, options)
        _pending.append(lazy)
        return lazy


def _make_dispatcher(func: Callable[..., Any], options: dict[str, Any] | None) -> Any:
    return _numba.njit(func) if options is None else _numba.njit(**options)(func)


class LazyKernel:
    """A numba kernel whose dispatcher is made on first use (see the module's text).

    Calling it calls the dispatcher; any attribute the Python function does not give
    (``signatures``, ``targetoptions``, ...) is the dispatcher's. ``py_func`` is the Python
    function, at hand without numba.
    """

    def __init__(self, py_func: Callable[..., Any], options: dict[str, Any] | None) -> None:
        self.py_func = py_func
        self._options = options
        self._dispatcher: Any = None
        functools.update_wrapper(self, py_func)

    def dispatcher(self) -> Any:
        """Return numba's dispatcher of this kernel (importing numba on the first need)."""
        if self._dispatcher is None:
            _load_numba()
        return self._dispatcher

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        d = self._dispatcher
        if d is None:
            d = self.dispatcher()
        return d(*args, **kwargs)

    @property
    def _numba_type_(self) -> Any:
        # numba's typeof of any object asks for this: a lazy kernel is typed as its dispatcher
        return self.dispatcher()._numba_type_

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_dispatcher", "_options", "py_func"):
            raise AttributeError(name)
        return getattr(self.dispatcher(), name)

    def __get__(self, obj: Any, objtype: Any = None) -> Any:
        # as numba's dispatcher: a kernel stored on a class binds like a function
        return self if obj is None else types.MethodType(self, obj)

    def __reduce__(self) -> tuple[Any, tuple[str, str]]:
        return _named, (self.py_func.__module__, self.py_func.__qualname__)

    def __repr__(self) -> str:
        state = "compiled on first use" if self._dispatcher is None else repr(self._dispatcher)
        return f"<lazy numba kernel {self.py_func.__qualname__}: {state}>"


def _named(module: str, qualname: str) -> Any:
    # a pickled kernel: the module's own object of that name (the dispatcher once made)
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _load_numba() -> None:
    """Import numba and make the dispatcher of every pending lazy kernel; return None."""
    global _numba
    with _lock:
        if _numba is None:
            _start_tables()
            import numba

            _numba = numba
        made: dict[int, Any] = {}
        while _pending:
            lazy = _pending.pop(0)
            lazy._dispatcher = _make_dispatcher(lazy.py_func, lazy._options)
            made[id(lazy)] = lazy._dispatcher
        if made:
            _rebind(made)


def _rebind(made: dict[int, Any]) -> None:
    # The dispatchers take the lazy kernels' places in the aigtool modules' globals, where
    # Python calls them and numba finds them as globals of the kernels it compiles; a lazy
    # kernel kept elsewhere (an attribute, a closure) still works through its dispatcher.
    for name, mod in list(sys.modules.items()):
        if not (name == "aigtool" or name.startswith("aigtool.")) or mod is None:
            continue
        scope = vars(mod)
        for key, value in list(scope.items()):
            if type(value) is LazyKernel and id(value) in made:
                scope[key] = made[id(value)]


# numba's own names a kernel module may use through this module (it names it `numba`): each
# imports numba when first looked up. Only these: anything else is an AttributeError, so that
# a look for an attribute (``getattr(numba, "py_func", None)`` over a module's names) imports
# nothing.
_NUMBA_NAMES = frozenset({"prange", "literal_unroll", "objmode", "types", "typed", "typeof",
                          "from_dtype", "config", "get_num_threads", "set_num_threads",
                          "get_thread_id", "__version__"})


def __getattr__(name: str) -> Any:
    if name not in _NUMBA_NAMES:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    _load_numba()
    return getattr(_numba, name)


def start_numba() -> None:
    """Return None after readying scipy's BLAS and LAPACK tables for numba without scipy.linalg.

    With numba imported, loads the tables now (once); otherwise the lazy kernels load them
    before they import numba, and nothing is loaded until a kernel runs. Nothing is loaded
    when scipy.linalg is already imported (nothing left to save) or when scipy's files are not
    where they are expected (then numba imports them as it always did).
    """
    if "numba" in sys.modules:
        _start_tables()


def _start_tables() -> None:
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
