"""`python -m aigtool ...`: the same as the `aigtool` console script."""

from __future__ import annotations

import sys

from aigtool.cli import main

if __name__ == "__main__":
    sys.exit(main())
