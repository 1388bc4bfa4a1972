"""Exception classes, one per layer.

Every message names the file, the place in it (byte offset, line, message index, topic), what was
expected and what was found, so that the CLI can print it as one line.
"""

from __future__ import annotations


class AigtoolError(Exception):
    """Base class of every error aigtool reports to the user."""


class ConfigError(AigtoolError):
    """A configuration or rules file is malformed or holds a value out of range."""


class IngestError(AigtoolError):
    """A log could not be read or decoded."""


class MapFileError(AigtoolError):
    """A `.aig` map file is corrupt, truncated or of a newer format version."""


class OutputError(AigtoolError):
    """An output could not be written (exists without --force, unwritable, ...)."""
