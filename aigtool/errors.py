"""Exception classes, one per layer: every error aigtool reports to the user is defined here.

Every message names the file, the place in it (byte offset, line, message index, topic), what was
expected and what was found, so that the CLI can print it as one line (``Error: ...``, exit 1).

Two exceptions live elsewhere on purpose: ``DiffError`` (``aigtool/commands/diff.py``) is a click
exception that carries ``aigtool diff``'s exit code 2, and ``DecodeError`` of the ROS decoders in
``aigtool/ingest/`` is a ``ValueError`` internal to ingest: the readers handle a message that
does not match its layout, and what reaches the user is an :class:`IngestError` or a counted
defect.
"""

from __future__ import annotations


class AigtoolError(Exception):
    """Base class of every error aigtool reports to the user."""


class ConfigError(AigtoolError):
    """A configuration or rules file is malformed or holds a value out of range."""


class IngestError(AigtoolError):
    """A log could not be read or decoded."""


class SurveyError(IngestError):
    """A survey file could not be read: missing, malformed, empty, or in unknown units."""


class MapFileError(AigtoolError):
    """A `.aig` map file is corrupt, truncated or of a newer format version."""


class OutputError(AigtoolError):
    """An output could not be written (exists without --force, unwritable, ...)."""


class BuildDirError(AigtoolError):
    """A build directory is missing, none is remembered, or its summary cannot be read."""


class DecisionsError(AigtoolError):
    """A ``decisions.csv`` or ``footholds.aig`` is missing or malformed, or a footholds option
    is out of range."""


class MetricsError(AigtoolError):
    """An input of `aigtool metrics` (build, decisions.csv, truth.csv) is missing or malformed."""


class PortError(AigtoolError):
    """The serial port cannot be opened or was lost."""
