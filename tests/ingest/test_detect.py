"""Format detection from content, the format table, and the errors for what is not a log."""

from __future__ import annotations

from pathlib import Path

import pytest
from synthetic import synthetic_records

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest import detect
from aigtool.ingest.detect import READERS, SIGNATURES, detect_format, open_log, reader_class
from aigtool.ingest.log import LogReader
from aigtool.ingest.writers import write_log

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    recs = synthetic_records(0.3)
    # Suffixes that lie: the content decides.
    names = {"mcap": "a.bag", "ros1": "b.mcap", "serial": "c.db3", "ros2": "d_bag"}
    return {fmt: write_log(recs, d / name, fmt, cfg=Config()) for fmt, name in names.items()}


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "serial", "ros2"])
def test_format_comes_from_the_content_not_the_suffix(logs: dict[str, Path], fmt: str) -> None:
    assert detect_format(logs[fmt]) == fmt
    with open_log(logs[fmt]) as log:
        assert log.format == fmt
        assert isinstance(log, reader_class(fmt))
        assert log.message_count > 0


def test_rosbag2_storage_files_alone(tmp_path: Path) -> None:
    # A bare .db3, and a zstd-compressed storage file, open as ros2 logs.
    talker = DATA / "rosbag2_talker_sqlite3" / "talker.db3"
    assert detect_format(talker) == "ros2"
    assert open_log(talker).message_count == 20
    import zstandard

    packed = tmp_path / "talker.db3.zstd"
    packed.write_bytes(zstandard.ZstdCompressor().compress(talker.read_bytes()))
    assert detect_format(packed) == "ros2"
    with open_log(packed) as log:
        assert log.message_count == 20 and "zstd file compression" in log.detail


def test_the_table_covers_every_reader() -> None:
    assert set(READERS) == {"mcap", "ros2", "ros1", "serial"}
    for fmt in READERS:
        assert issubclass(reader_class(fmt), LogReader)
        assert reader_class(fmt).format == fmt
    assert {s.fmt for s in SIGNATURES if s.fmt} <= set(READERS)
    assert all(s.refusal for s in SIGNATURES if not s.fmt)


@pytest.mark.parametrize(("head", "match"), [
    (b"#ROSRECORD V1.2\n" + bytes(100), r"ROS bag format 1\.2 \(#ROSRECORD V1\.2\) is not "
                                        r"supported; convert it to format 2\.0 first"),
    (b"#ROSBAG V1.3\n" + bytes(100), r"ROS bag of an unsupported version"),
    (b"LASF" + bytes(300), r"not a log: LAS/LAZ point cloud \(use it as a survey with "
                           r"`aigtool metrics --survey`\)"),
    (b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n",
     r"not a log: PCD point cloud \(use it as a survey"),
    (b"VERSION .7\nFIELDS x y z\nSIZE 4 4 4\n", r"not a log: PCD point cloud"),
    (b"ply\nformat binary_little_endian 1.0\n", r"not a log: PLY point cloud or mesh"),
    (b"\x89AIG\r\n\x1a\n" + bytes(40), r"not a log: an aigtool map file"),
    (b"\x1f\x8b\x08\x00" + bytes(40), r"not a log: a compressed archive"),
    (b"PK\x03\x04" + bytes(40), r"not a log: a compressed archive"),
    (b"hello, this is text\n", r"not a recognised log \(first bytes 68 65 6c 6c 6f 2c 20 74\); "
                               r"expected an MCAP file"),
])
def test_refusals_are_one_line_naming_the_file(tmp_path: Path, head: bytes, match: str) -> None:
    p = tmp_path / "x.bin"
    p.write_bytes(head)
    with pytest.raises(IngestError, match=match) as info:
        open_log(p)
    text = str(info.value)
    assert text.startswith(f"{p}: ") and "\n" not in text


def test_missing_and_empty_files(tmp_path: Path) -> None:
    with pytest.raises(IngestError, match=r"nope\.mcap: no such file or folder"):
        open_log(tmp_path / "nope.mcap")
    (tmp_path / "empty.bag").write_bytes(b"")
    with pytest.raises(IngestError, match=r"empty\.bag: empty file, not a log"):
        open_log(tmp_path / "empty.bag")


def test_folder_that_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(IngestError, match="folder without metadata.yaml and without rosbag2"):
        open_log(tmp_path)


def test_unreadable_file_is_an_ingest_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                            ) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"\x89MCAP0\r\n")
    real_open = open

    def deny(path: object, *args: object, **kw: object) -> object:
        if str(path) == str(p):
            raise PermissionError(13, "Permission denied")
        return real_open(path, *args, **kw)  # type: ignore[call-overload]

    monkeypatch.setattr("builtins.open", deny)
    with pytest.raises(IngestError, match=r"x\.mcap: cannot read: permission denied"):
        detect.detect_format(p)


def test_config_topics_reach_the_reader(logs: dict[str, Path]) -> None:
    cfg = Config()
    cfg.topics.laser = "/somewhere/else"
    with open_log(logs["mcap"], cfg=cfg) as log:
        use = {t.name: t.use for t in log.topics}
    assert use["/laser/range"] == "Range ir (by radiation_type INFRARED)"
