"""Forked children that die with their parent (``build``'s PNG worker, ``live``'s snapshots).

A child forked to write files must not outlive the process that forked it: it would keep the
caller's stdout open (a script waiting on the output hangs) and would go on writing into a
directory its parent no longer owns. :func:`bind_to_parent` runs in the child right after the
fork: it asks the kernel to kill the child when the parent dies (Linux ``PR_SET_PDEATHSIG``),
then checks that the parent is still the process that forked it, since the parent may have
died before the request was made. :func:`parent_alive` is checked again before anything is
renamed into the output directory. :func:`fork_bound` forks such a child to run one piece of
work.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
from collections.abc import Callable

__all__ = ["bind_to_parent", "fork_bound", "parent_alive"]

_PR_SET_PDEATHSIG = 1


def bind_to_parent(parent_pid: int) -> bool:
    """Return whether this child is bound to `parent_pid`; exit at once if it is already gone.

    Parameters
    ----------
    parent_pid : int
        ``os.getpid()`` of the parent, taken before the fork.

    Returns
    -------
    bool
        True when the kernel kills this process with its parent (``PR_SET_PDEATHSIG``); False
        where that request is not available (the caller then relies on :func:`parent_alive`).
    """
    bound = False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        bound = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        bound = False
    if not parent_alive(parent_pid):
        os._exit(1)
    return bound


def parent_alive(parent_pid: int) -> bool:
    """Return whether the parent of this process is still `parent_pid` (not re-parented)."""
    return os.getppid() == parent_pid


def fork_bound(work: Callable[[], None]) -> int:
    """Return the pid of a forked child that runs `work` bound to this process, then exits.

    The child dies with this process (:func:`bind_to_parent`) and never returns into the
    caller's code nor runs its exit handlers: it leaves with exit code 0 once `work` returned,
    1 on any exception. The caller reaps it (``os.waitpid``).

    Raises
    ------
    OSError
        No child can be forked.
    """
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (measured by the callers' tests through it)
        code = 1
        try:
            bind_to_parent(parent)
            work()
            code = 0
        except BaseException:  # noqa: BLE001, S110 - any failure is the exit code
            pass
        finally:
            os._exit(code)
    return pid
