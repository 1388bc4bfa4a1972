"""rosbag2 reader: storage plugins, compression, metadata versions, split files, quirks."""

from __future__ import annotations

import random
import shutil
import sqlite3
import struct
from pathlib import Path
from typing import Any

import pytest
from ruamel.yaml import YAML
from synthetic import synthetic_records

from aigtool.config import Config
from aigtool.errors import IngestError
from aigtool.ingest.ros.encode import encode_records, ros2_definition
from aigtool.ingest.ros.names import IMU
from aigtool.ingest.rosbag2 import Rosbag2Log

DATA = Path(__file__).resolve().parents[1] / "data"


def write_bag(path: Path, seconds: float = 0.4, *, storage: str = "sqlite3",
              compression: str = "", t0_ns: int = 1_000_000_000, version: int = 9) -> Path:
    """A rosbag2 bag of the synthetic stream, written by rosbags."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    w = Writer(path, version=version, storage_plugin=plugin)  # type: ignore[arg-type]
    if compression:
        mode = {"file": CompressionMode.FILE, "message": CompressionMode.MESSAGE,
                "storage": CompressionMode.STORAGE}[compression]
        w.set_compression(mode, CompressionFormat.ZSTD)
    conns: dict[str, Any] = {}
    with w:
        for out in encode_records(synthetic_records(seconds, t0_ns=t0_ns), Config(),
                                     cdr=True):
            if out.topic not in conns:
                text, h = ros2_definition(out.msgtype)
                conns[out.topic] = w.add_connection(out.topic, out.msgtype, msgdef=text,
                                                    rihs01=h)
            w.write(conns[out.topic], out.t_ns, out.data)
    return path


def rosbags_messages(path: Path) -> list[tuple[int, str, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(path) as r:
        return [(t, c.topic, bytes(d)) for c, t, d in r.messages()]


def our_messages(log: Rosbag2Log) -> list[tuple[int, str, bytes]]:
    topic = {c.key: c.topic for c in log.connections}
    return [(t, topic[k], bytes(d)) for t, k, d in log._raw()]


def load_meta(bag: Path) -> dict[str, Any]:
    doc: dict[str, Any] = YAML(typ="safe", pure=True).load((bag / "metadata.yaml").read_text())
    return doc


def save_meta(bag: Path, doc: dict[str, Any]) -> None:
    yaml = YAML(typ="safe", pure=True)
    yaml.default_flow_style = False
    with open(bag / "metadata.yaml", "w") as f:
        yaml.dump(doc, f)


# ---------------------------------------------------------------- reading

@pytest.mark.parametrize(("storage", "compression"), [
    ("sqlite3", ""), ("sqlite3", "message"), ("sqlite3", "file"), ("mcap", ""),
    ("mcap", "storage"), ("mcap", "message"),
])
def test_storage_and_compression_read_like_rosbags(tmp_path: Path, storage: str,
                                                   compression: str) -> None:
    bag = write_bag(tmp_path / "bag", storage=storage, compression=compression)
    log = Rosbag2Log(bag, Config())
    ours = our_messages(log)
    assert sorted(ours) == sorted(rosbags_messages(bag))
    assert [t for t, _, _ in ours] == sorted(t for t, _, _ in ours)
    assert log.message_count == len(ours)
    assert f"{storage} storage" in log.detail
    n = sum(1 for r in synthetic_records(0.4) if type(r).__name__ != "ScanRequest")
    assert len(list(log.records())) == n
    assert log.defects.notes == []


@pytest.mark.parametrize("version", list(range(1, 10)))
def test_metadata_versions_1_to_9(tmp_path: Path, version: int) -> None:
    bag = write_bag(tmp_path / "bag")
    doc = load_meta(bag)
    info = doc["rosbag2_bagfile_information"]
    info["version"] = version
    dropped = {1: ["compression_format", "compression_mode"], 4: ["offered_qos_profiles"],
               5: ["files"], 6: ["custom_data"], 7: ["type_description_hash"],
               8: ["ros_distro"]}
    for since, keys in dropped.items():
        if version < since:
            for k in keys:
                info.pop(k, None)
                for t in info["topics_with_message_count"]:
                    t["topic_metadata"].pop(k, None)
    save_meta(bag, doc)
    log = Rosbag2Log(bag, Config())
    assert log.detail.startswith(f"rosbag2 v{version}, sqlite3 storage")
    assert log.message_count == len(rosbags_messages(bag))


def test_qos_mismatch_quirk_talker_sqlite3_and_mcap() -> None:
    # metadata.yaml's QoS differ from the storage's: rosbags 0.11.9 silently yields nothing.
    for name in ("rosbag2_talker_sqlite3", "rosbag2_talker_mcap"):
        log = Rosbag2Log(DATA / name, Config())
        assert log.message_count == 20
        assert len(our_messages(log)) == 20
        assert {t.name: t.count for t in log.topics} == {"/topic": 10, "/rosout": 10,
                                                         "/parameter_events": 0}
        assert len(rosbags_messages(DATA / name)) in (0, 20)


def test_relative_paths_with_the_folder_name(tmp_path: Path) -> None:
    # PlotJuggler's rosbag2_test: relative_file_paths is "rosbag2_test/rosbag2_test_0.db3".
    bag = write_bag(tmp_path / "rosbag2_test")
    doc = load_meta(bag)
    info = doc["rosbag2_bagfile_information"]
    info["relative_file_paths"] = [f"rosbag2_test/{p}" for p in info["relative_file_paths"]]
    save_meta(bag, doc)
    assert Rosbag2Log(bag, Config()).message_count > 0


def test_split_bag_is_merged_in_time_order(tmp_path: Path) -> None:
    a = write_bag(tmp_path / "a", storage="mcap", t0_ns=1_000_000_000)
    b = write_bag(tmp_path / "b", storage="mcap", t0_ns=1_200_000_000)  # overlaps a
    bag = tmp_path / "split"
    bag.mkdir()
    shutil.copy(a / "a.mcap", bag / "split_0.mcap")
    shutil.copy(b / "b.mcap", bag / "split_1.mcap")
    doc = load_meta(a)
    info = doc["rosbag2_bagfile_information"]
    info["relative_file_paths"] = ["split_0.mcap", "split_1.mcap"]
    info["message_count"] *= 2
    for t in info["topics_with_message_count"]:
        t["message_count"] *= 2
    save_meta(bag, doc)
    log = Rosbag2Log(bag, Config())
    ours = our_messages(log)
    assert len(ours) == len(rosbags_messages(a)) * 2
    assert [t for t, _, _ in ours] == sorted(t for t, _, _ in ours)
    assert "2 files" in log.detail
    assert all(t.connections == 1 for t in log.topics)


def test_folder_without_metadata(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag")
    (bag / "metadata.yaml").unlink()
    log = Rosbag2Log(bag, Config())
    assert log.message_count > 0
    assert any("no metadata.yaml" in n for n in log.defects.notes)


def test_parent_folder_hint(tmp_path: Path) -> None:
    write_bag(tmp_path / "outer" / "inner")
    with pytest.raises(IngestError, match=r"did you mean .*outer/inner\?"):
        Rosbag2Log(tmp_path / "outer", Config())


def test_bare_db3_and_db3_zstd(tmp_path: Path) -> None:
    plain = write_bag(tmp_path / "plain")
    packed = write_bag(tmp_path / "packed", compression="file")
    a = Rosbag2Log(plain / "plain.db3", Config())
    b = Rosbag2Log(packed / "packed.db3.zstd", Config())
    assert our_messages(a) == our_messages(b) == our_messages(Rosbag2Log(plain, Config()))


def test_metadata_disagreeing_with_the_storage_is_noted(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag")
    doc = load_meta(bag)
    doc["rosbag2_bagfile_information"]["message_count"] = 3
    doc["rosbag2_bagfile_information"]["starting_time"]["nanoseconds_since_epoch"] = 5
    save_meta(bag, doc)
    notes = Rosbag2Log(bag, Config()).defects.notes
    assert any("counts 3 messages" in n for n in notes)
    assert any("gives start 5 ns" in n for n in notes)


def _custom_db3(path: Path) -> Path:
    """A schema-3 db3 (no definitions) with a custom type and a standard Imu topic."""
    con = sqlite3.connect(path)
    con.executescript(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
        "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
        "timestamp INTEGER NOT NULL, data BLOB NOT NULL);")
    con.execute("INSERT INTO topics VALUES (1, '/map', 'grid_map_msgs/msg/GridMap', 'cdr', '')")
    con.execute("INSERT INTO topics VALUES (2, '/imu', 'sensor_msgs/msg/Imu', 'cdr', '')")
    imu = next(o for o in encode_records(synthetic_records(0.05), Config(), cdr=True)
               if o.msgtype == IMU)
    con.execute("INSERT INTO messages VALUES (1, 1, 10, x'00010000aabbcc')")
    con.execute("INSERT INTO messages VALUES (2, 2, 20, ?)", (imu.data,))
    con.commit()
    con.close()
    return path


def test_type_without_definition_is_listed_as_undecodable(tmp_path: Path) -> None:
    log = Rosbag2Log(_custom_db3(tmp_path / "c.db3"), Config())
    topics = {t.name: t for t in log.topics}
    assert topics["/map"].definition == "none"
    assert "cannot be decoded" in topics["/map"].reason
    assert topics["/imu"].definition == "built-in" and topics["/imu"].use == "Imu"
    assert [type(r).__name__ for r in log.records()] == ["Imu"]


# ---------------------------------------------------------------- broken bags

@pytest.mark.parametrize(("edit", "match"), [
    (lambda d: d["rosbag2_bagfile_information"].pop("storage_identifier"),
     r"metadata\.yaml: key 'rosbag2_bagfile_information\.storage_identifier' missing"),
    (lambda d: d["rosbag2_bagfile_information"].update(version=10),
     r"rosbag2 metadata version 10 is not supported"),
    (lambda d: d["rosbag2_bagfile_information"].update(relative_file_paths=["gone.db3"]),
     r"lists storage file 'gone\.db3', which is not in"),
    (lambda d: d["rosbag2_bagfile_information"].update(compression_mode="file",
                                                       compression_format="lz4"),
     r"compression_format 'lz4' is not supported"),
    (lambda d: d["rosbag2_bagfile_information"].update(compression_mode="file",
                                                       compression_format="zstd"),
     r"expected a zstd-compressed file"),
    (lambda d: d.clear(), r"expected a 'rosbag2_bagfile_information' mapping"),
])
def test_bad_metadata(tmp_path: Path, edit: Any, match: str) -> None:
    bag = write_bag(tmp_path / "bag", 0.1)
    doc = load_meta(bag)
    edit(doc)
    save_meta(bag, doc)
    with pytest.raises(IngestError, match=match):
        Rosbag2Log(bag, Config())


def test_not_yaml(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", 0.1)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(IngestError, match=r"metadata\.yaml: not valid YAML"):
        Rosbag2Log(bag, Config())


def test_storage_file_of_unknown_kind(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", 0.1)
    (bag / "bag.db3").write_bytes(b"hello world, not a database" * 10)
    with pytest.raises(IngestError, match=r"bag\.db3: not a rosbag2 storage file"):
        Rosbag2Log(bag, Config())


def test_bad_zstd_message(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", 0.1, compression="message")
    con = sqlite3.connect(bag / "bag.db3")
    con.execute("UPDATE messages SET data = x'28b52ffd0000ffff' WHERE id = 3")
    con.commit()
    con.close()
    with pytest.raises(IngestError, match=r"bag\.db3: message 2 \(log time \d+ ns\): bad zstd"):
        list(Rosbag2Log(bag, Config()).records())


def test_messages_of_an_undefined_topic(tmp_path: Path) -> None:
    p = _custom_db3(tmp_path / "c.db3")
    con = sqlite3.connect(p)
    con.execute("INSERT INTO messages VALUES (3, 9, 30, x'00')")
    con.commit()
    con.close()
    with pytest.raises(IngestError, match="refers to topic id 9"):
        Rosbag2Log(p, Config())


def _fuzz(tmp_path: Path, data: bytes, opener: Any, n: int = 40, seed: int = 0,
          name: str = "fuzz.db3") -> int:
    rnd = random.Random(seed)
    size = len(data)
    cases = [data[:c] for c in sorted({*range(0, 128, 7), *rnd.sample(range(size), n)})]
    for off in sorted(rnd.sample(range(size), n)):
        b = bytearray(data)
        b[off] ^= 1 << rnd.randrange(8)
        cases.append(bytes(b))
    p = tmp_path / name
    errors = 0
    for i, blob in enumerate(cases):
        p.write_bytes(blob)
        try:
            log = opener(p)
            sum(1 for _ in log.message_times())
            sum(1 for _ in log.records())
            log.close()
        except IngestError as exc:
            assert "\n" not in str(exc) and str(p) in str(exc), (i, str(exc))
            errors += 1
        except Exception as exc:  # pragma: no cover - the assertion reports it
            raise AssertionError(f"case {i}: {type(exc).__name__}: {exc}") from exc
    return errors


def test_truncated_or_flipped_db3_reads_or_raises_ingest_error(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", 0.3)
    data = (bag / "bag.db3").read_bytes()
    assert _fuzz(tmp_path, data, lambda q: Rosbag2Log(q, Config())) > 0


def test_truncated_or_flipped_db3_zstd(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", 0.3, compression="file")
    data = (bag / "bag.db3.zstd").read_bytes()
    assert _fuzz(tmp_path, data, lambda q: Rosbag2Log(q, Config()), n=25,
                 name="fuzz.db3.zstd") > 0


def test_sqlite_fixture_struct(tmp_path: Path) -> None:
    # The encapsulation header of every stored message is CDR little-endian.
    log = Rosbag2Log(DATA / "rosbag2_talker_sqlite3", Config())
    assert all(struct.unpack_from("<H", d)[0] == 0x0100 for _, _, d in log._raw())
