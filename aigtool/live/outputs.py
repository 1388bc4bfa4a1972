"""The output directory of a live session: checked before anything starts, then prepared."""

from __future__ import annotations

from pathlib import Path

from aigtool.errors import OutputError

__all__ = ["check_outputs", "prepare_outputs"]


def check_outputs(out_dir: Path, capture: Path, force: bool) -> None:
    """Refuse outputs that hold an input, exist without `force` or are no directory."""
    from aigtool.report.files import check_replaceable

    # live writes its files into out_dir (it never removes the directory itself): refuse a
    # directory that holds an input, and a capture path that is one.
    check_replaceable(out_dir, directory=True, working_dir=False)
    check_replaceable(capture, directory=False)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: exists and is not a directory")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise OutputError(f"{out_dir} exists and is not empty; use --force to overwrite")
    if capture.exists() and not force:
        raise OutputError(f"{capture} exists; use --force to overwrite")


def prepare_outputs(out_dir: Path, capture: Path, force: bool) -> None:
    """Create the output directories; with `force`, remove a previous session's leftovers."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        capture.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{out_dir}: cannot create: {exc.strerror or exc}") from None
    if force:
        import shutil

        for p in [out_dir / "summary.json", out_dir / ".final",
                  *out_dir.glob(".snapshot-*.tmp")]:
            if p.is_dir():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
