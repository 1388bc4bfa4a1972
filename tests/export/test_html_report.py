"""`aigtool report`: one self-contained HTML page, rendered in headless Chromium."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from cli_capture import run_cli

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="Chromium is not installed (Debian's package `chromium`; "
                             "`scripts/setup.sh test` installs it)")

# Appended to a copy of the page: after load, the title says how many pictures decoded, and
# each one that did not is a console error.
PROBE = ("<script>window.addEventListener('load',function(){var a=Array.prototype.slice.call("
         "document.images);var ok=a.filter(function(i){return i.complete&&i.naturalWidth>0;});"
         "document.title='IMAGES '+ok.length+'/'+a.length+' '+ok.map(function(i){return i.alt;})"
         ".join(',');a.forEach(function(i){if(!(i.naturalWidth>0))console.error('broken image '"
         "+i.alt);});console.log('probe done');});</script>")


run = run_cli


@pytest.fixture(scope="module")
def report(walk_build: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    build, sim = walk_build
    out = tmp_path_factory.mktemp("report") / "report.html"
    code, _, err = run("report", str(build), "-o", str(out), "--survey",
                       str(sim / "survey.ply"), "--truth", str(sim / "truth.csv"))
    assert code == 0, err
    return out


def test_the_page_is_self_contained_and_holds_every_section(report: Path) -> None:
    text = report.read_text(encoding="utf-8")
    for heading in ("What the log held", "Maps", "Footholds", "Scan requests over time",
                    "Metrics against the survey", "Provenance"):
        assert f"<h2>{heading}</h2>" in text
    # no network: every src is a data URI, nothing links out
    srcs = re.findall(r'src="([^"]*)"', text)
    assert len(srcs) == 5 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in text and "https://" not in text and "<link" not in text
    assert "input_sha256" in text and "expected" in text


def test_the_page_is_deterministic(report: Path, walk_build: tuple[Path, Path],
                                   tmp_path: Path) -> None:
    build, sim = walk_build
    again = tmp_path / "again.html"
    code, _, err = run("report", str(build), "-o", str(again), "--survey",
                       str(sim / "survey.ply"), "--truth", str(sim / "truth.csv"))
    assert code == 0, err
    assert again.read_bytes() == report.read_bytes()


@needs_chromium
def test_chromium_renders_the_page_without_console_errors(report: Path, tmp_path: Path
                                                         ) -> None:
    assert CHROMIUM is not None
    probe = tmp_path / "probe.html"
    probe.write_text(report.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"),
                     encoding="utf-8")
    flags = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run([*flags, "--enable-logging=stderr", "--v=0",
                          "--virtual-time-budget=5000", "--dump-dom", probe.as_uri()],
                         capture_output=True, text=True, timeout=180, check=True)
    title = re.search(r"<title>IMAGES (\d+)/(\d+) ([^<]*)</title>", dom.stdout)
    assert title is not None, dom.stdout[:500]
    assert title.group(1) == title.group(2) == "5"
    assert {"elevation.png", "credibility.png", "classification"} <= \
        set(title.group(3).split(","))
    console = [ln for ln in dom.stderr.splitlines() if "CONSOLE" in ln]
    assert console and all('"probe done"' in ln for ln in console), console
    shot = tmp_path / "page.png"
    subprocess.run([*flags, "--window-size=1200,3000", f"--screenshot={shot}",
                    report.as_uri()], capture_output=True, timeout=180, check=True)
    from PIL import Image

    with Image.open(shot) as im:
        assert im.size == (1200, 3000)
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 50  # the maps are drawn, not a blank page


@pytest.mark.parametrize("case", ["not a build", "exists"])
def test_bad_input(case: str, walk_build: tuple[Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "r.html"
    target = str(walk_build[0])
    if case == "not a build":
        target = str(tmp_path)
    else:
        out.write_text("keep")
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = run("report", target, "-o", str(out))
    assert code == 1 and len(err.strip().splitlines()) == 1 and err.startswith("Error: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_the_classification_picture_names_the_builds_world_frame(
        walk_build: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    import matplotlib.axes

    from aigtool.report.buildview import read_build
    from aigtool.report.html import classification_png

    view = read_build(walk_build[0])
    assert json.loads((walk_build[0] / "summary.json").read_text())["world_frame"] == "odom"
    view.summary["world_frame"] = "site_map"
    labels: list[str] = []
    real = matplotlib.axes.Axes.set_xlabel
    monkeypatch.setattr(matplotlib.axes.Axes, "set_xlabel",
                        lambda ax, text, *a, **k: labels.append(text) or real(ax, text, *a, **k))
    assert classification_png(view).startswith(b"\x89PNG")
    assert labels == ["x [m] (site_map)"]
