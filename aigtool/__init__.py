"""aigtool: the advanced inference grid (AIG) of LAURON III, from logs to maps and footholds."""

from __future__ import annotations

__version__ = "0.1.0"
