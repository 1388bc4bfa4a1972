"""Tests of atomic outputs, the map-file wrappers and the provenance record."""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import numpy as np
import pytest

import aigtool
from aigtool.config import Config
from aigtool.errors import IngestError, MapFileError, OutputError
from aigtool.grid.mapfile import encode_map
from aigtool.report import files
from aigtool.report.files import atomic_output_dir, load_map, save_map, write_bytes_atomic
from aigtool.report.provenance import bag_folder_files, provenance, rules_sha256, sha256_file


def siblings(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir())


def current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


# ------------------------------------------------------------------ atomic_output_dir

def test_output_dir_appears_only_when_the_block_succeeds(tmp_path: Path) -> None:
    final = tmp_path / "out"
    with atomic_output_dir(final, force=False) as tmp:
        assert tmp.parent == tmp_path and tmp != final and tmp.is_dir()
        (tmp / "map.aig").write_bytes(b"x")
        assert not final.exists()
    assert (final / "map.aig").read_bytes() == b"x"
    assert siblings(tmp_path) == ["out"]


def test_output_dir_gets_umask_permissions_not_0700(tmp_path: Path) -> None:
    with atomic_output_dir(tmp_path / "out", force=False):
        pass
    mode = stat.S_IMODE((tmp_path / "out").stat().st_mode)
    assert mode == 0o777 & ~current_umask()


def test_failed_block_leaves_nothing_and_propagates(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_output_dir(tmp_path / "out", force=False) as tmp:
            (tmp / "half.png").write_bytes(b"half")
            raise RuntimeError("boom")
    assert siblings(tmp_path) == []


def test_existing_dir_without_force_is_refused_before_any_work(tmp_path: Path) -> None:
    final = tmp_path / "out"
    final.mkdir()
    (final / "old.txt").write_text("keep")
    ran = False
    with pytest.raises(OutputError, match=rf"^{final} exists; use --force to overwrite$"):
        with atomic_output_dir(final, force=False):
            ran = True
    assert not ran
    assert (final / "old.txt").read_text() == "keep"
    assert siblings(tmp_path) == ["out"]


def test_existing_file_at_the_dir_path_is_refused_too(tmp_path: Path) -> None:
    (tmp_path / "out").write_text("a file")
    with pytest.raises(OutputError, match="exists; use --force"):
        with atomic_output_dir(tmp_path / "out", force=False):
            pass


def test_force_replaces_only_after_the_new_output_is_complete(tmp_path: Path) -> None:
    final = tmp_path / "out"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with atomic_output_dir(final, force=True) as tmp:
        (tmp / "new.txt").write_text("new")
        assert (final / "old.txt").read_text() == "old"
    assert siblings(final) == ["new.txt"]
    assert siblings(tmp_path) == ["out"]


def test_force_with_a_failing_block_keeps_the_old_output(tmp_path: Path) -> None:
    final = tmp_path / "out"
    final.mkdir()
    (final / "old.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_output_dir(final, force=True) as tmp:
            (tmp / "new.txt").write_text("new")
            raise KeyboardInterrupt
    assert siblings(final) == ["old.txt"]
    assert siblings(tmp_path) == ["out"]


def test_output_appearing_during_the_block_is_not_clobbered(tmp_path: Path) -> None:
    final = tmp_path / "out"
    with pytest.raises(OutputError, match="exists; use --force"):
        with atomic_output_dir(final, force=False) as tmp:
            (tmp / "new.txt").write_text("new")
            final.mkdir()  # someone else made it meanwhile (empty: rename would replace it)
    assert siblings(final) == []
    assert siblings(tmp_path) == ["out"]


def test_force_replaces_a_file_at_the_dir_path(tmp_path: Path) -> None:
    (tmp_path / "out").write_text("a file")
    with atomic_output_dir(tmp_path / "out", force=True) as tmp:
        (tmp / "a").write_text("1")
    assert siblings(tmp_path / "out") == ["a"]


def test_missing_parents_are_created(tmp_path: Path) -> None:
    with atomic_output_dir(tmp_path / "a" / "b" / "out", force=False) as tmp:
        (tmp / "f").write_text("1")
    assert (tmp_path / "a" / "b" / "out" / "f").read_text() == "1"


def test_unwritable_parent_is_an_output_error(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a dir")
    with pytest.raises(OutputError, match="cannot create"):
        with atomic_output_dir(tmp_path / "file" / "out", force=False):
            pass


# ------------------------------------------------------------------ write_bytes_atomic

def test_write_bytes_atomic_writes_refuses_and_forces(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "a.bin"
    assert write_bytes_atomic(path, b"one", force=False) == path
    assert path.read_bytes() == b"one"
    with pytest.raises(OutputError, match=rf"^{path} exists; use --force to overwrite$"):
        write_bytes_atomic(path, b"two", force=False)
    assert path.read_bytes() == b"one"
    write_bytes_atomic(path, b"two", force=True)
    assert path.read_bytes() == b"two"
    assert siblings(path.parent) == ["a.bin"]
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~current_umask()


def test_write_bytes_atomic_refuses_a_directory(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="is a directory, expected a file path"):
        write_bytes_atomic(tmp_path, b"x", force=True)


def test_failed_write_leaves_the_old_file_and_no_temp(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "a.bin"
    path.write_bytes(b"old")

    def broken_fsync(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", broken_fsync)
    with pytest.raises(OutputError, match=rf"^{path}: cannot write: No space left on device$"):
        write_bytes_atomic(path, b"new", force=True)
    assert path.read_bytes() == b"old"
    assert siblings(tmp_path) == ["a.bin"]


def test_no_clobber_without_force_falls_back_where_links_fail(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_links(src: object, dst: object) -> None:
        raise OSError(1, "Operation not permitted")

    monkeypatch.setattr(files.os, "link", no_links)
    path = tmp_path / "a.bin"
    write_bytes_atomic(path, b"one", force=False)
    assert path.read_bytes() == b"one"
    with pytest.raises(OutputError, match="exists; use --force"):
        write_bytes_atomic(path, b"two", force=False)
    assert siblings(tmp_path) == ["a.bin"]


# ------------------------------------------------------------------ save_map / load_map

def test_save_and_load_map_round_trip(tmp_path: Path) -> None:
    layers = {"base/occ": np.full((2, 3, 4), 0.5, np.float32),
              "global/elevation": np.array([[np.nan, 0.25]], np.float32)}
    meta = {"provenance": {"tool_version": aigtool.__version__}}
    path = save_map(tmp_path / "m.aig", layers, meta, force=False)
    assert path.read_bytes() == encode_map(layers, meta)
    got, got_meta = load_map(path)
    assert got_meta == meta
    np.testing.assert_array_equal(got["global/elevation"], layers["global/elevation"])
    with pytest.raises(OutputError, match="exists; use --force"):
        save_map(path, layers, meta, force=False)


def test_load_map_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(MapFileError, match=rf"^{tmp_path / 'no.aig'}: no such map file$"):
        load_map(tmp_path / "no.aig")
    with pytest.raises(MapFileError, match="is a directory, expected a map file"):
        load_map(tmp_path)
    bad = tmp_path / "bad.aig"
    bad.write_bytes(encode_map({"a": np.zeros(3)}, {})[:-5])
    with pytest.raises(MapFileError, match=rf"^{bad}: truncated at byte"):
        load_map(bad)


def test_load_map_unreadable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "locked.aig"
    path.write_bytes(b"x")

    def denied(self: Path) -> bytes:
        raise PermissionError(13, "Permission denied")

    # chmod 0 does not stop root, so the refusal is simulated where the file is read.
    monkeypatch.setattr(Path, "read_bytes", denied)
    with pytest.raises(MapFileError, match=rf"^{path}: cannot read map file: Permission denied$"):
        load_map(path)


# ------------------------------------------------------------------ provenance

def make_bag(folder: Path) -> Path:
    folder.mkdir()
    (folder / "metadata.yaml").write_bytes(b"rosbag2_bagfile_information:\n  version: 5\n")
    (folder / "run_0.db3").write_bytes(b"sqlite part 0")
    (folder / "run_1.db3").write_bytes(b"sqlite part 1")
    return folder


def test_sha256_of_a_file_is_the_plain_digest(tmp_path: Path) -> None:
    path = tmp_path / "log.mcap"
    blob = bytes(range(256)) * 9000  # > 2 chunks of 1 MiB
    path.write_bytes(blob)
    assert sha256_file(path) == hashlib.sha256(blob).hexdigest()


def test_sha256_of_a_bag_folder_covers_metadata_and_storage_in_sorted_order(
        tmp_path: Path) -> None:
    bag = make_bag(tmp_path / "bag")
    assert [p.name for p in bag_folder_files(bag)] == ["metadata.yaml", "run_0.db3", "run_1.db3"]
    expected = hashlib.sha256()
    for name in ["metadata.yaml", "run_0.db3", "run_1.db3"]:
        blob = (bag / name).read_bytes()
        expected.update(name.encode() + b"\0" + len(blob).to_bytes(8, "little") + blob)
    digest = sha256_file(bag)
    assert digest == expected.hexdigest()
    (bag / "notes.txt").write_text("not part of the bag")
    (bag / "run_0.db3-wal").write_bytes(b"journal")
    assert sha256_file(bag) == digest
    (bag / "run_1.db3").rename(bag / "run_2.db3")
    assert sha256_file(bag) != digest


def test_sha256_file_errors(tmp_path: Path) -> None:
    with pytest.raises(IngestError, match=r"nope\.mcap: no such file"):
        sha256_file(tmp_path / "nope.mcap")
    (tmp_path / "d").mkdir()
    with pytest.raises(IngestError, match="a directory without metadata.yaml"):
        sha256_file(tmp_path / "d")


def test_provenance_holds_the_four_hashes_and_nothing_else(tmp_path: Path) -> None:
    log = tmp_path / "log.serial"
    log.write_bytes(b"\xaa\x55frames")
    rules_file = tmp_path / "my.rules"
    rules_file.write_bytes(b"rule 1\n")
    cfg = Config()
    record = provenance(log, cfg, rules_file)
    assert record == {"config_sha256": cfg.sha256(),
                      "input_sha256": hashlib.sha256(b"\xaa\x55frames").hexdigest(),
                      "rules_sha256": hashlib.sha256(b"rule 1\n").hexdigest(),
                      "tool_version": aigtool.__version__}
    assert provenance(log, Config(), b"rule 1\n") == record
    cfg.grid.cred_min = 0.3
    assert provenance(log, cfg, rules_file)["config_sha256"] != record["config_sha256"]


def test_rules_sha256_accepts_a_ruleset_bytes_or_path_and_refuses_str(tmp_path: Path) -> None:
    class RuleSetLike:
        sha256 = hashlib.sha256(b"text").hexdigest()

    assert rules_sha256(RuleSetLike()) == hashlib.sha256(b"text").hexdigest()
    assert rules_sha256(b"text") == RuleSetLike.sha256
    with pytest.raises(TypeError, match="got str"):
        rules_sha256("default.rules")
    with pytest.raises(TypeError, match="got int"):
        rules_sha256(5)


def test_a_real_ruleset_hashes_like_its_file() -> None:
    rules_mod = pytest.importorskip("aigtool.rules")
    ruleset = rules_mod.load_rules(None)
    path = Path(rules_mod.DEFAULT_RULES_PATH)
    assert rules_sha256(ruleset) == rules_sha256(path) == rules_sha256(path.read_bytes())
