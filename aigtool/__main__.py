"""`python -m aigtool ...`: the same as the `aigtool` console script."""

from __future__ import annotations

from aigtool.cli import main

if __name__ == "__main__":
    main()
