"""The docstring Examples of the grid core run and give what they show."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import aigtool.grid

MODULES = sorted(m.name for m in pkgutil.walk_packages(aigtool.grid.__path__, "aigtool.grid."))


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, verbose=False)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
