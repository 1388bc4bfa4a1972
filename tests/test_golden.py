"""Fresh builds of the sample logs match the golden maps in tests/golden/ (the CI workflow of
docs/ci.md, run on the project itself).

`pytest --update-golden` rebuilds the sample logs and writes the golden maps anew (on purpose:
the diff of the build output is then the change under review); the tests then skip.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from cli_capture import run_cli

from aigtool.report.diff import diff_files
from aigtool.report.files import load_map

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "golden"
SAMPLES = {"parcours": REPO / "sample_logs" / "parcours" / "parcours.mcap",
           "outdoor": REPO / "sample_logs" / "outdoor" / "outdoor.mcap"}




@pytest.fixture(scope="module")
def fresh_builds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Build directories of `aigtool build` on both sample logs (about 5 s each)."""
    work = tmp_path_factory.mktemp("golden")
    builds = {}
    # The build remembers itself in ./aigtool-out/latest: keep that out of the checkout.
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)
        for name, log in SAMPLES.items():
            out = work / name
            code, _, err = run_cli("build", str(log), "-o", str(out), "--quiet")
            assert code == 0, err
            builds[name] = out
    return builds


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_fresh_build_matches_golden(name: str, fresh_builds: dict[str, Path],
                                    update_golden: bool) -> None:
    golden = GOLDEN / f"{name}.aig"
    fresh = fresh_builds[name] / "map.aig"
    if update_golden:
        shutil.copyfile(fresh, golden)
        pytest.skip(f"--update-golden: wrote {golden.relative_to(REPO)} from a fresh build of "
                    f"{SAMPLES[name].relative_to(REPO)}")
    assert golden.is_file(), f"{golden} missing: run `pytest --update-golden` to create it"
    code, out, err = run_cli("diff", str(golden), str(fresh_builds[name]), "--exact")
    assert code == 0, (f"fresh build of {name} differs from {golden.name} (if the change is "
                       f"deliberate: `pytest --update-golden`):\n{out}{err}")
    assert "equal (tolerance: exact" in out


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_fresh_provenance_matches_golden(name: str, fresh_builds: dict[str, Path],
                                         update_golden: bool) -> None:
    if update_golden:
        pytest.skip("--update-golden: golden maps rewritten")
    _, golden_meta = load_map(GOLDEN / f"{name}.aig")
    _, fresh_meta = load_map(fresh_builds[name] / "map.aig")
    # Same log, config and rules; the tool version alone may move on without new golden files
    # (the grids pin the behaviour; a release bump does not change them).
    keys = ("input_sha256", "config_sha256", "rules_sha256")
    assert {k: fresh_meta["provenance"][k] for k in keys} == \
        {k: golden_meta["provenance"][k] for k in keys}
    result = diff_files(GOLDEN / f"{name}.aig", fresh_builds[name], exact=True)
    assert result.equal and not result.meta and not result.layers
