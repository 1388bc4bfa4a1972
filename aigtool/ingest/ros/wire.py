"""The byte-level pieces the ROS decoders and encoders share: units, formats, the error."""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence

from aigtool.ingest.records import Record


class DecodeError(ValueError):
    """A message does not match the layout of its type (short, or lengths out of bounds)."""


NS = 1_000_000_000
"""Nanoseconds per second (ROS stamps are sec + nsec)."""

U32 = struct.Struct("<I")
D3 = struct.Struct("<3d")
D4 = struct.Struct("<4d")

CDR_LE = b"\x00\x01\x00\x00"
"""The CDR encapsulation header of little-endian CDR, no options."""

Decoder = Callable[[bytes, int], "Sequence[Record] | str"]
"""Decodes one message (bytes, log time ns) to records, or returns the reason it skips it."""
