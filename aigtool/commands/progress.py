"""How a long command shows its work on stderr: one helper for build, compare, export, report,
simulate and batch.

A command's work is a few stages (reading the log, mapping, writing the outputs, ...). On a
terminal the current stage is one line, ``build: mapping [#######-------] 48%``, drawn again as
the work goes on and cleared when the stage ends; elsewhere (a pipe, a file, CI) each stage is
one line when it starts, ``build: mapping``. ``--quiet`` shows neither. ``-v`` adds a line with
the time of each stage when it ends, ``build: mapping: 3.21 s``, and the whole command's,
``build: total 5.02 s``. stdout stays the command's own (tables, JSON), untouched.

The library reports through two plain callables, so that it knows nothing of this module:
``stage(name)`` when a stage starts (the previous one ends) and ``progress(done, total)``
within a stage (docs/architecture.md, "Progress").
"""

from __future__ import annotations

import sys
import time
from types import TracebackType
from typing import IO

BAR_WIDTH = 30
REDRAW_S = 0.1
"""A terminal's bar is drawn again at most this often (and at the end of its stage)."""


def is_terminal(stream: IO[str]) -> bool:
    """Return whether `stream` is a terminal (where a bar can be drawn and redrawn)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class Progress:
    """The stages of one command on stderr: a bar on a terminal, a line per stage elsewhere.

    Parameters
    ----------
    command : str
        Names the command at the start of every line (``build``).
    quiet : bool
        Show nothing (``--quiet``).
    verbose : bool
        Add each stage's time when it ends, and the total (``-v``).
    t0 : float, optional
        ``time.perf_counter()`` at the start of the command (the total covers it); now if None.
    stream : file, optional
        Where it writes; stderr if None.
    """

    def __init__(self, command: str, *, quiet: bool = False, verbose: bool = False,
                 t0: float | None = None, stream: IO[str] | None = None) -> None:
        self.command = command
        self.quiet = quiet
        self.verbose = verbose
        self.stream = stream if stream is not None else sys.stderr
        self.terminal = not quiet and is_terminal(self.stream)
        self.t0 = time.perf_counter() if t0 is None else t0
        self._name: str | None = None
        self._started = 0.0
        self._drawn = 0.0
        self._shown = False  # a bar line is on the terminal

    # ------------------------------------------------------------ what the work calls

    def stage(self, name: str) -> None:
        """End the current stage (if any) and start `name`."""
        self._end_stage()
        self._name = name
        self._started = time.perf_counter()
        if self.quiet:
            return
        if self.terminal:
            self._draw(None, force=True)
        else:
            self._write(f"{self.command}: {name}")

    def update(self, done: int, total: int, note: str = "") -> None:
        """Show that `done` of `total` units of the current stage are done (a terminal's bar)."""
        if not self.terminal or self._name is None:
            return
        now = time.perf_counter()
        if done < total and now - self._drawn < REDRAW_S:
            return
        self._draw((done, total, note))

    def say(self, text: str) -> None:
        """Write one message line (not with --quiet), below any bar."""
        if self.quiet:
            return
        self._clear()
        self._write(f"{self.command}: {text}")
        if self._name is not None and self.terminal:
            self._draw(None, force=True)

    def finish(self) -> None:
        """End the last stage; with -v, write the total time."""
        self._end_stage()
        if self.verbose and not self.quiet:
            self._write(f"{self.command}: total {time.perf_counter() - self.t0:.2f} s")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is None:
            self.finish()
        else:  # the error's own line follows: leave no half-drawn bar before it
            self._clear()

    # ------------------------------------------------------------ drawing

    def _end_stage(self) -> None:
        if self._name is None:
            return
        self._clear()
        if self.verbose and not self.quiet:
            self._write(f"{self.command}: {self._name}: "
                        f"{time.perf_counter() - self._started:.2f} s")
        self._name = None

    def _draw(self, counts: tuple[int, int, str] | None, force: bool = False) -> None:
        line = f"{self.command}: {self._name}"
        if counts is not None:
            done, total, note = counts
            frac = min(max(done / total, 0.0), 1.0) if total > 0 else 1.0
            n = int(frac * BAR_WIDTH)
            line += f" [{'#' * n}{'-' * (BAR_WIDTH - n)}] {frac:4.0%}"
            if note:
                line += f"  {note}"
        elif not force:
            return
        self.stream.write(f"\r\x1b[K{line}")
        self.stream.flush()
        self._drawn = time.perf_counter()
        self._shown = True

    def _clear(self) -> None:
        if self._shown:
            self.stream.write("\r\x1b[K")
            self.stream.flush()
            self._shown = False

    def _write(self, line: str) -> None:
        self.stream.write(line + "\n")
        self.stream.flush()
