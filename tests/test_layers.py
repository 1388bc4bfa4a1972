"""Package layering (docs/decisions.md): an import never runs upward, the core does no I/O."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "aigtool"

# Top to bottom; a module may import its own layer and the layers below it.
LAYERS: list[set[str]] = [
    {"cli", "commands", "__main__"},
    {"live", "batch"},
    {"pipeline", "build", "buildsummary", "chunk", "closedloop", "compare", "replay", "api",
     "fastpath"},
    {"footholds", "robot", "sim"},
    {"report", "ingest"},
    {"grid", "config", "errors", "rules", "sensors", "diskcache", "jit", "__init__"},
]
# Libraries that touch files, the terminal or the GUI stack: not in the numeric core.
IO_LIBRARIES = {"click", "matplotlib", "open3d", "pandas", "rosbags", "mcap", "mcap_ros2",
                "serial", "sqlite3", "shutil", "tempfile", "subprocess"}


def layer_of(top: str) -> int:
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"aigtool.{top} is in no layer of tests/test_layers.py")


def imports_of(path: Path) -> list[tuple[int, str]]:
    """Return (line, module) of every import, except those under ``if TYPE_CHECKING:``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    typing_only: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            typing_only |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
    out = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_imports_never_run_upward(path: Path) -> None:
    rel = path.relative_to(PKG)
    own = layer_of(rel.parts[0].removesuffix(".py"))
    for line, name in imports_of(path):
        parts = name.split(".")
        if parts[0] != "aigtool" or len(parts) == 1:
            continue
        target = layer_of(parts[1])
        assert target >= own, f"{rel}:{line} imports {name}, a layer above it"


@pytest.mark.parametrize("package", ["grid", "footholds"])
def test_the_core_does_no_io(package: str) -> None:
    for path in sorted((PKG / package).glob("*.py")):
        for line, name in imports_of(path):
            assert name.split(".")[0] not in IO_LIBRARIES, \
                f"{path.relative_to(PKG)}:{line} imports {name}"
        text = path.read_text(encoding="utf-8")
        for call in ("open(", "print(", ".read_bytes(", ".write_bytes(", ".read_text(",
                     ".write_text("):
            assert call not in text.replace("# ", ""), f"{path.relative_to(PKG)} calls {call}"


def test_ruff_is_clean() -> None:
    # ruff is a test dependency (pyproject [test]); run it as a module of this interpreter
    result = subprocess.run([sys.executable, "-m", "ruff", "check", "aigtool", "tests",
                             "bench"], cwd=PKG.parent, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
