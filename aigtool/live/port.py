"""The serial port of a live session: opened by name, read into the capture, reopened when lost.

:class:`SerialLine` waits for bytes with ``select``, appends them to the capture file (flushed
and synced at least every :data:`FLUSH_EVERY_S`), reopens the port by name when it vanishes
(for ``--reconnect`` seconds) and writes scan requests back to the robot.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from typing import IO, Any

from aigtool.errors import PortError

__all__ = ["FLUSH_EVERY_S", "READ_BYTES", "PortError", "SerialLine", "open_port", "port_reason"]

FLUSH_EVERY_S = 0.5
"""The capture is flushed (and synced to disk) at least this often."""
READ_BYTES = 65536


def open_port(name: str, baud: int) -> Any:
    """Return the opened port (pyserial), or raise :class:`PortError` naming it."""
    import serial

    try:
        return serial.Serial(name, baud, timeout=0, write_timeout=0.5, exclusive=True)
    except serial.SerialException as exc:
        raise PortError(f"{name}: {port_reason(exc)}") from None
    except (OSError, ValueError) as exc:
        raise PortError(f"{name}: cannot open the port: {exc}") from None


def port_reason(exc: Exception) -> str:
    """Return why a port could not be opened, in words a user can act on."""
    import errno

    code = getattr(exc, "errno", None)
    text = str(exc)
    if code == errno.ENOENT or "No such file" in text:
        return "no such port"
    if code == errno.EACCES or "Permission denied" in text:
        return ("permission denied (add yourself to the group that owns the device, e.g. "
                "dialout, and log in again)")
    if code in (errno.EBUSY, errno.EAGAIN) or "exclusively lock" in text:
        return "port busy: another program has it open"
    if "Could not configure port" in text or code == errno.ENOTTY:
        return f"not a serial port ({text})"
    return f"cannot open the port: {text}"


class SerialLine:
    """The serial port: bytes off it and into the capture file; reopened by name when it
    vanishes; scan requests written to it.

    Parameters
    ----------
    name, baud : str, int
        The port's device name and speed (to reopen it).
    reconnect_s : float
        How long a vanished port is retried before the session ends.
    port : serial.Serial
        The opened port (:func:`open_port`).
    capture : file, optional
        Receives every byte read.
    say : callable
        Receives the one-line messages (port lost, reconnected).
    stop : threading.Event
        Set by SIGINT/SIGTERM: also ends a reconnection.
    """

    def __init__(self, name: str, baud: int, reconnect_s: float, port: Any,
                 capture: IO[bytes] | None, say: Callable[[str], None],
                 stop: threading.Event) -> None:
        self.name = name
        self.baud = baud
        self.reconnect_s = reconnect_s
        self.port = port
        self.capture = capture
        self.say = say
        self.stop = stop                    # set by SIGINT/SIGTERM: also ends a reconnection
        self.lost: str | None = None        # set when the port is gone for good
        self.reconnects = 0
        self.last_byte_mono = time.monotonic()
        self._last_flush = time.monotonic()

    def read(self, timeout_s: float) -> bytes | None:
        """Wait up to `timeout_s` for bytes and return what is there (recorded in the capture);
        b"" if nothing came or the port came back after vanishing, None once it is gone for
        good (``lost`` says why)."""
        import select

        import serial

        try:
            ready, _, _ = select.select([self.port.fileno()], [], [], timeout_s)
            data = self.port.read(READ_BYTES) if ready else b""
        except (serial.SerialException, OSError, ValueError, TypeError) as exc:
            return b"" if self._reconnect(exc) else None
        now = time.monotonic()
        if data:
            self.last_byte_mono = now
            if self.capture is not None:
                self.capture.write(data)
        if self.capture is not None and now - self._last_flush >= FLUSH_EVERY_S:
            self.flush()
        return data

    def waiting(self) -> int:
        """Return how many received bytes wait in the driver's buffer (0 if unknown)."""
        try:
            return int(self.port.in_waiting)
        except Exception:  # a vanished port: the next read reports it
            return 0

    def flush(self) -> None:
        """Write the capture to disk now."""
        self._last_flush = time.monotonic()
        if self.capture is None:
            return
        self.capture.flush()
        with contextlib.suppress(OSError):
            os.fsync(self.capture.fileno())

    def _reconnect(self, exc: Exception) -> bool:
        port = self.name
        self.flush()
        with contextlib.suppress(Exception):
            self.port.close()
        budget = self.reconnect_s
        self.say(f"{port}: port lost ({exc}); retrying for {budget:g} s")
        t0 = time.monotonic()
        while not self.stop.is_set():
            try:
                new = open_port(port, self.baud)
            except PortError as err:
                if time.monotonic() - t0 >= budget:
                    self.lost = (f"{port}: port lost and not back within {budget:g} s "
                                 f"({str(err).removeprefix(port + ': ')})")
                    return False
                self.stop.wait(0.2)
                continue
            self.port = new
            self.reconnects += 1
            self.say(f"{port}: reconnected after {time.monotonic() - t0:.1f} s")
            return True
        return False

    def send(self, data: bytes) -> bool:
        """Write `data` to the robot; False if the port is not there to take it."""
        try:
            self.port.write(data)
            return True
        except Exception:  # the next read notices a lost port and reconnects
            return False

