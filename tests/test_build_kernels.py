"""The list of kernels a build calls (aigtool/build.py ``BUILD_KERNELS``), checked on a real build.

The list tells whether the first build must compile (``grid_kernels_cold``, the progress note
"compiling the grid kernels (once)"); a kernel missing from it would make that note wrong.
The check runs in a fresh interpreter, where no kernel has been called yet.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "sample_logs" / "parcours" / "parcours.mcap"

_FIRST_CALLS = """\
import importlib, json, sys
import numba  # noqa: F401 - the dispatcher class must exist before it is patched
from numba.core.dispatcher import Dispatcher

first = []
plain = Dispatcher._compile_for_args


def recording(self, *args, **kwargs):
    first.append(self)
    return plain(self, *args, **kwargs)


Dispatcher._compile_for_args = recording
from aigtool.build import BUILD_KERNELS
from aigtool.cli import main

main(["build", sys.argv[1], "-o", sys.argv[2], "--quiet"])
names = {}
for module, name in BUILD_KERNELS:
    names[id(getattr(importlib.import_module(module), name))] = f"{module}.{name}"
seen = []
for d in first:
    n = names.get(id(d), d.py_func.__module__ + "." + d.py_func.__qualname__)
    if n not in seen:
        seen.append(n)
print(json.dumps({"called": seen, "listed": [f"{m}.{n}" for m, n in BUILD_KERNELS]}))
"""


def test_the_build_kernels_are_the_kernels_a_build_calls_in_order(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-c", _FIRST_CALLS, str(SAMPLE), str(tmp_path / "o")],
                       env=env, cwd=tmp_path, capture_output=True, text=True, check=True)
    got = json.loads(r.stdout.splitlines()[-1])
    assert got["called"] == got["listed"]
