"""What a reader does with a damaged container: refuse it (``--strict``) or skip and report.

A robot that loses power leaves a log cut anywhere; a bad sector leaves one chunk whose CRC or
compressed frame does not check. Outside strict mode a reader keeps every complete chunk or
record before the damage, skips the damaged one and goes on where the container allows it, and
reports each place once in the log's :class:`~aigtool.ingest.records.LogDefects`: the bytes
lost, the CRC errors, and a note naming the byte offset and, where the container says, the log
time range that was lost (docs/formats.md, "Damaged logs").
"""

from __future__ import annotations

import hashlib

from aigtool.errors import IngestError
from aigtool.ingest.records import LogDefects


class DamageLog:
    """Where a container is damaged: raise (strict) or count and note each place once.

    Parameters
    ----------
    label : str
        How errors and notes name the file.
    defects : LogDefects
        Where skipped bytes, CRC errors and notes go.
    strict : bool
        Raise an :class:`IngestError` at the first damage instead.
    """

    def __init__(self, label: str, defects: LogDefects, strict: bool) -> None:
        self.label = label
        self.defects = defects
        self.strict = strict
        self._places: set[int] = set()
        self._seen: dict[bytes, int] = {}

    def report(self, offset: int, nbytes: int, what: str, *, crc: bool = False,
               span: tuple[int, int] | None = None) -> None:
        """Record damage at `offset` (`what` names the place), or raise in strict mode.

        Raises
        ------
        IngestError
            In strict mode: ``"<file>: <what>"``.
        """
        if self.strict:
            raise IngestError(f"{self.label}: {what}")
        if offset in self._places:
            return
        self._places.add(offset)
        self.defects.bytes_skipped += nbytes
        self.defects.crc_errors += int(crc)
        lost = f", log time {span[0]} to {span[1]} ns lost" if span is not None else ""
        note = f"{what}: {nbytes:,} bytes skipped{lost}"
        if note not in self.defects.notes:
            self.defects.notes.append(note)

    def repeated(self, body: bytes, offset: int, what: str) -> bool:
        """Return whether `body` repeats one seen at another offset (then note it once).

        A chunk copied twice into a file (a writer's retry, a careless concatenation) would
        otherwise give its messages twice.
        """
        key = hashlib.blake2b(body, digest_size=16).digest()
        first = self._seen.setdefault(key, offset)
        if first == offset:
            return False
        if self.strict:
            raise IngestError(f"{self.label}: {what} at byte {offset:,} repeats the one at byte "
                              f"{first:,}")
        if offset not in self._places:
            self._places.add(offset)
            self.defects.notes.append(f"{what} at byte {offset:,} repeats the one at byte "
                                      f"{first:,}: read once")
        return True


def place(exc: IngestError, label: str) -> str:
    """Return an error's text without the leading ``"<label>: "`` (the place and the problem)."""
    text = str(exc)
    return text[len(label) + 2:] if text.startswith(label + ": ") else text
