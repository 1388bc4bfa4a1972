"""The docstring examples of report/ run as written (from the repository's root)."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
REPORT = REPO / "aigtool" / "report"


def report_modules() -> list[str]:
    out = []
    for path in sorted(REPORT.rglob("*.py")):
        rel = path.relative_to(REPO).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        if ">>>" in path.read_text(encoding="utf-8"):
            out.append(".".join(parts))
    return out


def test_there_are_examples() -> None:
    assert len(report_modules()) >= 4


@pytest.mark.parametrize("name", report_modules())
def test_examples(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 0 and result.failed == 0
