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


def test_info_with_its_prediction_imports_no_numba() -> None:
    # The dry run of the pipeline calls no compiled kernel: the kernel modules' lazy njit
    # (aigtool/jit.py) leaves numba unimported.
    log = REPO / "sample_logs" / "parcours" / "parcours.mcap"
    loaded = _modules_after(_cli(["info", str(log)]) + "\nimport sys, aigtool.jit\n"
                            "assert not aigtool.jit.numba_loaded()\n"
                            "assert 'aigtool.chunk.predict' in sys.modules\n")
    assert "aigtool.grid.integrate" in loaded and "aigtool.robot.pose" in loaded
    assert not {"numba", "llvmlite"} & loaded
    # nor what only a build's outputs need (aigtool/build.py imports them on first call), nor
    # importlib.metadata (rosbags' version comes from its dist-info folder), nor numpy.ma
    assert not {"aigtool.footholds", "aigtool.report.pictures", "multiprocessing",
                "importlib.metadata", "numpy.ma"} & loaded


def test_rosbags_version_read_from_its_folder_is_the_installed_one() -> None:
    from importlib.metadata import version

    from aigtool.ingest.ros.typestore import rosbags_version

    assert rosbags_version() == version("rosbags")


def test_lazy_kernels_become_numba_dispatchers_with_their_options() -> None:
    code = ("import pickle, sys\n"
            "import numpy as np\n"
            "from aigtool import jit\n"
            "from aigtool.grid import integrate, raycast\n"
            "from aigtool.robot import pose\n"
            "lazy = raycast.grow\n"
            "bare = jit.njit(lambda x: 2 * x)\n"
            "inlined = jit.njit(inline='always')(lambda x: x + 3)\n"
            "def twice(x):\n"
            "    return inlined(bare(x))\n"
            "calls = jit.njit(twice)\n"
            "assert getattr(jit, 'py_func', None) is None\n"  # a look for a name imports nothing
            "assert isinstance(lazy, jit.LazyKernel) and 'numba' not in sys.modules\n"
            "assert integrate._many_kernel.py_func.__closure__ is not None\n"
            "assert pickle.loads(pickle.dumps(lazy)) is lazy\n"
            "grown = lazy(np.arange(3, dtype=np.int64), 8)\n"  # the first call compiles
            "assert grown.shape[0] >= 8 and list(grown[:3]) == [0, 1, 2]\n"
            "from numba.core.registry import CPUDispatcher\n"
            # every lazy kernel made so far has its dispatcher, in place in the modules
            "for mod, name in ((raycast, 'grow'), (raycast, 'gather_rays'),\n"
            "                  (integrate, '_many_kernel'), (pose, '_leg_odometry_kernel')):\n"
            "    assert type(getattr(mod, name)) is CPUDispatcher, (mod, name)\n"
            "assert raycast.grow is lazy.dispatcher() and raycast.grow.py_func is lazy.py_func\n"
            "assert integrate._many_kernel.targetoptions['nogil'] is True\n"
            "assert bare.targetoptions.get('inline') is None\n"
            "assert inlined.targetoptions['inline'] == 'always'\n"
            "assert calls(4) == 11\n"  # lazy kernels called from a kernel as its globals
            "assert pickle.loads(pickle.dumps(lazy)) is raycast.grow\n"
            # a kernel made once numba is loaded is numba's dispatcher at once
            "late = jit.njit(cache=False)(lambda x: x + 1)\n"
            "assert type(late) is CPUDispatcher and late(1) == 2\n"
            "assert jit.typeof(1).name == 'int64'\n")  # numba's own names through the module
    loaded = _modules_after(code)
    assert "numba" in loaded
