"""Start-up: the light commands import no numpy; numba's first call imports no scipy.linalg.

Only which modules a process loads is checked here, never how long it takes (the figures are in
docs/performance.md, "Whole-process targets").
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from aigtool.cli import COMMANDS

REPO = Path(__file__).resolve().parents[1]


def _modules_after(code: str) -> set[str]:
    """Return the names of the modules loaded by a fresh interpreter after running `code`."""
    probe = (f"{code}\nimport sys\nprint(' '.join(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         cwd=REPO, check=True, env={"PYTHONPATH": str(REPO)})
    return set(out.stdout.splitlines()[-1].split())


def _cli(args: list[str]) -> str:
    return ("import contextlib, io\nfrom aigtool.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
            f"    main({args!r})")


def test_import_of_the_cli_loads_no_numpy() -> None:
    loaded = _modules_after("import aigtool.cli")
    assert "aigtool.cli" in loaded
    assert not {"numpy", "numba", "scipy"} & loaded


def test_version_and_help_load_no_numpy() -> None:
    for args in (["--version"], ["--help"], *([c, "--help"] for c in COMMANDS)):
        loaded = _modules_after(_cli(args))
        assert "click" in loaded, args
        assert "numpy" not in loaded, args


def test_the_api_stays_reachable_lazily() -> None:
    loaded = _modules_after("import aigtool\nassert callable(aigtool.open_build)\n"
                            "assert callable(aigtool.build)")
    assert "aigtool.api" in loaded


def test_a_build_pipeline_loads_no_scipy_linalg_and_blas_still_works() -> None:
    code = ("import sys\n"
            "from aigtool.config import Config\n"
            "from aigtool.pipeline import Pipeline\n"
            "from aigtool.rules import load_rules\n"
            "from aigtool.ingest.serial import decode_bytes\n"
            "from aigtool.sim.simulate import settings_from_config, simulate\n"
            "cfg = Config()\n"
            "sim = simulate(settings_from_config(cfg, 'parcours', duration_s=2.0), cfg)\n"
            "records, _ = decode_bytes(sim.serial_bytes)\n"
            "pipe = Pipeline(cfg, load_rules(None))\n"
            "pipe.feed(records)\n"
            "assert pipe.base_map is not None\n"
            "assert 'scipy.linalg' not in sys.modules, 'scipy.linalg was imported'\n"
            # numba's BLAS-backed functions still compile afterwards (they import it then)
            "import numba, numpy as np\n"
            "f = numba.njit(lambda a, b: np.dot(a, b))\n"
            "assert f(np.ones(3), np.ones(3)) == 3.0\n"
            "blas = sys.modules['scipy.linalg.cython_blas']\n"
            "import scipy.linalg\n"
            "from scipy.linalg import cython_blas\n"
            "assert cython_blas is blas\n")
    loaded = _modules_after(code)
    assert "scipy.linalg" in loaded
