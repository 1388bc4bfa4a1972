"""Tests of the `.aig` encoding: round trips, deterministic bytes, every defect a MapFileError."""

from __future__ import annotations

import hashlib
import json
import re
import struct
import tracemalloc
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from aigtool.errors import MapFileError
from aigtool.grid.mapfile import (
    ALIGNMENT,
    DIGEST_NBYTES,
    FORMAT_VERSION,
    MAGIC,
    PRELUDE_NBYTES,
    ZLIB_LEVEL,
    decode_map,
    encode_map,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "map-format.md"


def sample_layers() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    occ = rng.random((4, 3, 5)).astype(np.float32)
    elevation = rng.random((6, 2))
    elevation[1, 1] = np.nan
    return {
        "occ": occ,
        "count": rng.integers(0, 60000, size=(4, 3, 5)).astype(np.uint16),
        "t_last_ns": rng.integers(0, 2**62, size=(4, 3, 5)).astype(np.int64),
        "mask": rng.integers(0, 16, size=(4, 3, 5)).astype(np.uint8),
        "elevation": elevation,
        "offsets": np.array([-3, 7, 12], dtype=np.int32),
    }


SAMPLE_META: dict[str, Any] = {"geometry": {"resolution_xy_m": 0.05, "shape": [4, 3, 5]},
                               "provenance": {"input_sha256": "ab" * 32,
                                              "tool_version": "0.1.0"}}


def sample_bytes(*, compress: bool = True) -> bytes:
    return encode_map(sample_layers(), SAMPLE_META, compress=compress)


def reseal(header: dict, payload: bytes, *, version: int = FORMAT_VERSION) -> bytes:
    """Build a file around `header` with a correct checksum, to reach the checks behind it."""
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    start = -(-(PRELUDE_NBYTES + len(text)) // ALIGNMENT) * ALIGNMENT
    body = (struct.pack("<8sIIQ", MAGIC, version, len(text), len(payload)) + text
            + bytes(start - PRELUDE_NBYTES - len(text)) + payload)
    return body + hashlib.sha256(body).digest()


def good_entry(**changes: object) -> dict:
    """A raw layer entry; `stored_nbytes` follows `nbytes` unless given."""
    entry = {"codec": "raw", "dtype": "<f4", "name": "occ", "nbytes": 8, "offset": 0,
             "shape": [2], "stored_nbytes": changes.get("nbytes", 8)}
    entry.update(changes)
    return entry


def zlib_file(stream: bytes, *, nbytes: int = 8, shape: tuple[int, ...] = (2,),
              dtype: str = "<f4") -> tuple[bytes, int]:
    """A sealed file with one zlib layer 'occ' whose stored bytes are `stream` (padded to 64),
    and the byte where `stream` starts."""
    entry = good_entry(codec="zlib", dtype=dtype, nbytes=nbytes, shape=list(shape),
                       stored_nbytes=len(stream))
    data = reseal({"layers": [entry], "meta": {}, "version": 1},
                  stream + bytes(-len(stream) % ALIGNMENT))
    header_nbytes = struct.unpack_from("<I", data, 12)[0]
    return data, -(-(PRELUDE_NBYTES + header_nbytes) // ALIGNMENT) * ALIGNMENT


def realistic_base_layers(seed: int = 0, touched: int = 500_000) -> dict[str, np.ndarray]:
    """A default-size base map (160 x 160 x 200) with `touched` random cells at random values,
    the rest at the initial values (occ 0.5, cred 0, count 0, t_last_ns never, mask 0)."""
    rng = np.random.default_rng(seed)
    shape = (160, 160, 200)
    size = int(np.prod(shape))
    cells = rng.choice(size, touched, replace=False)
    occ = np.full(size, 0.5, np.float32)
    occ[cells] = rng.random(touched, dtype=np.float32)
    cred = np.zeros(size, np.float32)
    cred[cells] = rng.random(touched, dtype=np.float32)
    count = np.zeros(size, np.uint16)
    count[cells] = rng.integers(1, 50, touched)
    t_last_ns = np.full(size, np.iinfo(np.int64).min, np.int64)
    t_last_ns[cells] = 1_700_000_000 * 10**9 + rng.integers(0, 600 * 10**9, touched)  # 10 min
    mask = np.zeros(size, np.uint8)
    mask[cells] = rng.integers(1, 16, touched)  # four sensor kinds
    return {"base/occ": occ.reshape(shape), "base/cred": cred.reshape(shape),
            "base/count": count.reshape(shape), "base/t_last_ns": t_last_ns.reshape(shape),
            "base/sensor_mask": mask.reshape(shape)}


# ------------------------------------------------------------------ round trips and layout

@pytest.mark.parametrize("compress", [True, False])
def test_round_trip_keeps_values_dtypes_shapes_and_meta(compress: bool) -> None:
    layers = sample_layers()
    out, meta = decode_map(encode_map(layers, SAMPLE_META, compress=compress), "x.aig")
    assert list(out) == sorted(layers)
    for name, arr in layers.items():
        assert out[name].dtype == arr.dtype
        assert out[name].shape == arr.shape
        np.testing.assert_array_equal(out[name], arr)
        assert out[name].flags.writeable and out[name].flags.c_contiguous
    assert meta == SAMPLE_META


@pytest.mark.parametrize("compress", [True, False])
def test_nan_bit_patterns_and_special_shapes_survive(compress: bool) -> None:
    layers: dict[str, Any] = {"scalar": np.float64(2.5), "empty": np.zeros((0, 4), np.float32),
                              "flags": np.array([True, False, True]),
                              "nan": np.array([np.nan, -np.inf])}
    out, _ = decode_map(encode_map(layers, {}, compress=compress), "x")
    assert out["scalar"].shape == () and out["scalar"] == 2.5
    assert out["empty"].shape == (0, 4)
    assert out["flags"].dtype == np.bool_ and out["flags"].tolist() == [True, False, True]
    assert np.isnan(out["nan"][0]) and out["nan"][1] == -np.inf


def test_same_inputs_give_same_bytes_whatever_the_order() -> None:
    layers = sample_layers()
    reordered = dict(reversed(list(layers.items())))
    meta_reordered = {"provenance": dict(reversed(list(SAMPLE_META["provenance"].items()))),
                      "geometry": SAMPLE_META["geometry"]}
    assert encode_map(layers, SAMPLE_META) == encode_map(reordered, meta_reordered)
    assert encode_map(layers, SAMPLE_META) == sample_bytes()
    assert (encode_map(layers, SAMPLE_META, compress=False)
            == encode_map(reordered, meta_reordered, compress=False))


@pytest.mark.parametrize("compress", [True, False])
def test_layout_prelude_header_alignment_and_digest(compress: bool) -> None:
    data = sample_bytes(compress=compress)
    magic, version, header_nbytes, payload_nbytes = struct.unpack_from("<8sIIQ", data, 0)
    assert magic == MAGIC and version == FORMAT_VERSION == 1
    header = json.loads(data[PRELUDE_NBYTES:PRELUDE_NBYTES + header_nbytes])
    start = -(-(PRELUDE_NBYTES + header_nbytes) // ALIGNMENT) * ALIGNMENT
    assert len(data) == start + payload_nbytes + DIGEST_NBYTES
    assert data[-DIGEST_NBYTES:] == hashlib.sha256(data[:-DIGEST_NBYTES]).digest()
    assert [e["name"] for e in header["layers"]] == sorted(sample_layers())
    assert header["version"] == 1 and header["meta"] == SAMPLE_META
    layers = sample_layers()
    end = 0
    for entry in header["layers"]:
        assert (start + entry["offset"]) % ALIGNMENT == 0
        assert entry["offset"] == -(-end // ALIGNMENT) * ALIGNMENT  # packed in name order
        assert entry["dtype"][0] in "<|"
        assert entry["codec"] == ("zlib" if compress else "raw")
        raw = layers[entry["name"]].tobytes()
        assert entry["nbytes"] == len(raw)
        stored = data[start + entry["offset"]:start + entry["offset"] + entry["stored_nbytes"]]
        # A zlib layer is exactly what zlib.compress writes at the fixed level.
        assert stored == (zlib.compress(raw, ZLIB_LEVEL) if compress else raw)
        # Padding between layers is zeros.
        pad_end = -(-(entry["offset"] + entry["stored_nbytes"]) // ALIGNMENT) * ALIGNMENT
        assert data[start + entry["offset"] + entry["stored_nbytes"]:start + pad_end] == bytes(
            pad_end - entry["offset"] - entry["stored_nbytes"])
        end = entry["offset"] + entry["stored_nbytes"]
    assert payload_nbytes == -(-end // ALIGNMENT) * ALIGNMENT
    # Padding is zeros, so it cannot carry hidden state.
    assert data[PRELUDE_NBYTES + header_nbytes:start] == bytes(start - PRELUDE_NBYTES
                                                               - header_nbytes)


def test_big_endian_and_non_contiguous_inputs_are_stored_little_endian_c_order() -> None:
    base = np.arange(12, dtype=">f8").reshape(3, 4)
    data = encode_map({"a": base.T}, {})
    out, _ = decode_map(data, "x")
    assert out["a"].dtype.str == "<f8"
    np.testing.assert_array_equal(out["a"], base.T)
    assert data == encode_map({"a": np.ascontiguousarray(base.T, dtype="<f8")}, {})


def test_no_timestamp_or_environment_in_the_bytes() -> None:
    data = sample_bytes()
    header_nbytes = struct.unpack_from("<I", data, 12)[0]
    text = data[PRELUDE_NBYTES:PRELUDE_NBYTES + header_nbytes].decode("ascii")
    assert not re.search(r"time|date|host|user", text.lower().replace("t_last_ns", ""))


LAYER_DTYPES: Any = st.sampled_from([np.dtype(t) for t in (
    np.float32, np.float64, np.int64, np.uint16, np.uint8, np.int32, np.bool_, ">i2")])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(
    st.text(min_size=1, max_size=8),
    hnp.arrays(LAYER_DTYPES, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)),
    max_size=4), st.booleans())
def test_any_numeric_layers_round_trip(layers: dict[str, np.ndarray], compress: bool) -> None:
    meta = {"names": sorted(layers)}
    data = encode_map(layers, meta, compress=compress)
    assert data == encode_map(dict(reversed(list(layers.items()))), meta, compress=compress)
    out, meta_out = decode_map(data, "h")
    assert meta_out == meta and sorted(out) == sorted(layers)
    for name, arr in layers.items():
        assert out[name].shape == arr.shape
        assert out[name].dtype == arr.dtype.newbyteorder("<")
        np.testing.assert_array_equal(out[name], arr)


# ------------------------------------------------------------------ misuse when encoding

def test_encode_refuses_non_numeric_layers_bad_names_and_bad_meta() -> None:
    with pytest.raises(TypeError, match="layer 'words'.*numeric"):
        encode_map({"words": np.array(["a", "b"])}, {})
    with pytest.raises(TypeError, match="layer 'c'.*numeric"):
        encode_map({"c": np.array([1j])}, {})
    with pytest.raises(TypeError, match="non-empty strings"):
        encode_map({"": np.zeros(1)}, {})
    with pytest.raises(TypeError, match="non-empty strings"):
        encode_map({3: np.zeros(1)}, {})  # type: ignore[dict-item]
    with pytest.raises(TypeError, match="JSON-able"):
        encode_map({}, {"when": object()})
    with pytest.raises(ValueError, match="JSON cannot store"):
        encode_map({}, {"x": float("nan")})


# ------------------------------------------------------------------ every defect is a MapFileError

@pytest.mark.parametrize("compress", [True, False])
def test_every_truncation_is_a_map_file_error_naming_the_file(compress: bool) -> None:
    data = sample_bytes(compress=compress)
    for n in range(len(data)):
        with pytest.raises(MapFileError, match=r"^cut\.aig: ") as info:
            decode_map(data[:n], "cut.aig")
        if n >= PRELUDE_NBYTES:
            assert f"truncated at byte {n}" in str(info.value)
            assert f"expected {len(data)} bytes" in str(info.value)


@pytest.mark.parametrize("compress", [True, False])
def test_every_flipped_byte_is_detected(compress: bool) -> None:
    data = sample_bytes(compress=compress)
    for pos in range(len(data)):
        bad = bytearray(data)
        bad[pos] ^= 0x10
        with pytest.raises(MapFileError, match=r"^flip\.aig: "):
            decode_map(bytes(bad), "flip.aig")


def test_checksum_mismatch_names_the_digest_offset() -> None:
    data = bytearray(sample_bytes())
    data[-DIGEST_NBYTES - 1] ^= 0xFF  # last payload byte
    with pytest.raises(MapFileError,
                       match=rf"checksum mismatch.*at byte {len(data) - 32}.*corrupt"):
        decode_map(bytes(data), "m.aig")


def test_wrong_magic_empty_and_short_files() -> None:
    with pytest.raises(MapFileError, match=r"^p\.png: not an aigtool map file: expected magic"):
        decode_map(b"\x89PNG\r\n\x1a\n" + bytes(40), "p.png")
    with pytest.raises(MapFileError, match=r"^e\.aig: empty file"):
        decode_map(b"", "e.aig")
    with pytest.raises(MapFileError, match=r"truncated at byte 10: the prelude"):
        decode_map(MAGIC + b"\x01\x00", "s.aig")


def test_newer_version_names_both_versions() -> None:
    data = bytearray(sample_bytes())
    struct.pack_into("<I", data, 8, FORMAT_VERSION + 1)
    with pytest.raises(MapFileError,
                       match=rf"version {FORMAT_VERSION + 1} at byte 8 is newer than this aigtool "
                             rf"reads \(up to {FORMAT_VERSION}\); upgrade aigtool"):
        decode_map(bytes(data), "new.aig")
    # A newer file may have any layout behind the version: the check comes before everything.
    with pytest.raises(MapFileError, match="newer"):
        decode_map(MAGIC + struct.pack("<I", 99) + b"whatever follows", "new.aig")
    struct.pack_into("<I", data, 8, 0)
    with pytest.raises(MapFileError, match="invalid map format version 0 at byte 8"):
        decode_map(bytes(data), "zero.aig")


def test_trailing_bytes_are_refused() -> None:
    data = sample_bytes()
    with pytest.raises(MapFileError, match=rf"3 unexpected bytes after byte {len(data)}"):
        decode_map(data + b"abc", "t.aig")


def test_huge_header_length_is_refused_before_slicing() -> None:
    data = bytearray(sample_bytes())
    struct.pack_into("<I", data, 12, 0xFFFFFFFF)
    with pytest.raises(MapFileError, match="header length 4294967295 at byte 12"):
        decode_map(bytes(data), "h.aig")


@pytest.mark.parametrize(("entry", "message"), [
    (good_entry(dtype=">f4"), r"layer 'occ': expected a little-endian numeric dtype.*found '>f4'"),
    (good_entry(dtype="<U1"), r"layer 'occ': expected a little-endian numeric dtype"),
    (good_entry(dtype="|O"), r"layer 'occ': expected a little-endian numeric dtype"),
    (good_entry(shape=[-2]), r"layer 'occ': expected shape as a list of at most 32 non-negative "
                             r"integers, found \[-2\]"),
    (good_entry(shape=[1] * 33), r"layer 'occ': expected shape as a list of at most 32"),
    (good_entry(shape="2"), r"layer 'occ': expected shape as a list"),
    (good_entry(shape=[True]), r"layer 'occ': expected shape as a list"),
    (good_entry(nbytes=12), r"layer 'occ': nbytes is 12, expected 8 for shape \(2,\) of <f4"),
    (good_entry(offset=3, nbytes=8), r"layer 'occ': offset 3 is not a multiple of 64"),
    (good_entry(offset=-64), r"layer 'occ': expected non-negative integer offset"),
    (good_entry(offset=1.5), r"layer 'occ': expected non-negative integer offset"),
    (good_entry(stored_nbytes=-1), r"layer 'occ': expected non-negative integer offset, nbytes "
                                   r"and stored_nbytes, found .*stored_nbytes=-1"),
    (good_entry(stored_nbytes="8"), r"layer 'occ': expected non-negative integer offset"),
    (good_entry(offset=64), r"layer 'occ': stored bytes \d+\.\.\d+ run past the payload end"),
    (good_entry(codec="zlib", stored_nbytes=65),
     r"layer 'occ': stored bytes \d+\.\.\d+ run past the payload end at byte \d+"),
    (good_entry(codec="lz4"), r"layer 'occ': unknown codec 'lz4', expected one of raw, zlib"),
    (good_entry(codec=None), r"layer 'occ': unknown codec None"),
    (good_entry(codec=["zlib"]), r"layer 'occ': unknown codec \['zlib'\]"),
    (good_entry(stored_nbytes=4), r"layer 'occ': stored_nbytes is 4, expected nbytes \(8\) for "
                                  r"codec raw"),
    (good_entry(codec="zlib", nbytes=4 * 10**6, shape=[10**6], stored_nbytes=64),
     r"layer 'occ': nbytes is 4000000, more than 64 stored zlib bytes can decompress to"),
    (good_entry(codec="zlib", nbytes=4 * 10**30, shape=[10**30], stored_nbytes=64),
     r"layer 'occ': nbytes is 40{30}, more than 64 stored zlib bytes can decompress to"),
    (good_entry(name=""), r"header layer #0: expected a non-empty string name"),
    ({"name": "occ"}, r"header layer #0: expected an object with keys codec, dtype, name, "
                      r"nbytes, offset, shape, stored_nbytes"),
    ({k: v for k, v in good_entry().items() if k != "codec"},
     r"header layer #0: expected an object with keys codec"),
    (good_entry(extra=1), r"header layer #0: expected an object with keys"),
    ([1, 2], r"header layer #0: expected an object with keys"),
])
def test_bad_layer_entries_name_the_layer(entry: object, message: str) -> None:
    data = reseal({"layers": [entry], "meta": {}, "version": 1}, bytes(64))
    with pytest.raises(MapFileError, match=rf"^bad\.aig: {message}"):
        decode_map(data, "bad.aig")


def test_duplicate_and_overlapping_layers() -> None:
    dup = reseal({"layers": [good_entry(), good_entry(offset=64)], "meta": {}}, bytes(128))
    with pytest.raises(MapFileError, match="layer 'occ' appears twice"):
        decode_map(dup, "d.aig")
    overlap = reseal({"layers": [good_entry(nbytes=80, shape=[20]),
                                 good_entry(name="x", offset=64)], "meta": {}}, bytes(128))
    with pytest.raises(MapFileError, match="layer 'x' at payload offset 64 overlaps the previous "
                                           "layer, which ends at 80"):
        decode_map(overlap, "o.aig")
    # For a zlib layer the extent that counts is stored_nbytes, not nbytes.
    stream = zlib.compress(bytes(400))
    fits = reseal({"layers": [good_entry(codec="zlib", nbytes=400, shape=[100],
                                         stored_nbytes=len(stream)),
                              good_entry(name="x", offset=64)], "meta": {}},
                  stream + bytes(64 - len(stream)) + bytes(8))
    out, _ = decode_map(fits, "z.aig")
    assert out["occ"].tolist() == [0.0] * 100 and out["x"].tolist() == [0.0, 0.0]
    overlap = reseal({"layers": [good_entry(codec="zlib", nbytes=8, stored_nbytes=70),
                                 good_entry(name="x", offset=64)], "meta": {}}, bytes(128))
    with pytest.raises(MapFileError, match="layer 'x' at payload offset 64 overlaps the previous "
                                           "layer, which ends at 70"):
        decode_map(overlap, "o.aig")


# ------------------------------------------------------------------ zlib layers

def test_zlib_layer_decodes_and_mixes_with_raw_layers() -> None:
    values = np.array([1.5, -2.0], "<f4")
    data, _ = zlib_file(zlib.compress(values.tobytes(), 9))  # any level, any zlib writer
    assert decode_map(data, "z.aig")[0]["occ"].tolist() == [1.5, -2.0]
    stream = zlib.compress(values.tobytes())
    mixed = reseal({"layers": [good_entry(codec="zlib", name="a", stored_nbytes=len(stream)),
                               good_entry(name="b", offset=64)], "meta": {}},
                   stream + bytes(64 - len(stream)) + values.tobytes())
    out, _ = decode_map(mixed, "m.aig")
    assert out["a"].tolist() == out["b"].tolist() == [1.5, -2.0]
    assert out["a"].flags.writeable and out["a"].flags.c_contiguous


@pytest.mark.parametrize(("stream", "message"), [
    (b"", r"nbytes is 8, more than 0 stored zlib bytes can decompress to \(at most 1032x\)"),
    (b"not zlib", r"zlib data at byte {start} does not decompress: Error -3 .*incorrect "
                  r"header check"),
    (zlib.compress(bytes(8))[:-1], r"zlib data at byte {start} ends before the end of its "
                                   r"stream"),
    (zlib.compress(bytes(8))[:-4] + b"\0\0\0\0",
     r"zlib data at byte {start} does not decompress: .*incorrect data check"),
    (zlib.compress(bytes(4)), r"zlib data at byte {start} decompresses to 4 bytes, expected nbytes "
                              r"\(8\)"),
    (zlib.compress(bytes(9)), r"zlib data at byte {start} decompresses to more than nbytes \(8\) "
                              r"bytes"),
    (zlib.compress(bytes(8)) + b"xy", r"2 unexpected bytes after the zlib stream in its 13 "
                                      r"stored bytes at byte {start}"),
    (zlib.compress(bytes(8)) + zlib.compress(bytes(8)),
     r"11 unexpected bytes after the zlib stream in its 22 stored bytes"),
    (zlib.compress(bytes(8), wbits=-15), r"zlib data at byte {start} does not decompress"),  # raw
    (zlib.compress(bytes(8), wbits=31), r"zlib data at byte {start} does not decompress"),  # gzip
])
def test_bad_zlib_streams_name_the_layer_and_byte(stream: bytes, message: str) -> None:
    data, start = zlib_file(stream)
    with pytest.raises(MapFileError,
                       match=rf"^z\.aig: layer 'occ': {message.replace('{start}', str(start))}"):
        decode_map(data, "z.aig")


def test_zlib_layers_of_zero_bytes() -> None:
    data, _ = zlib_file(zlib.compress(b""), nbytes=0, shape=(0, 3))
    assert decode_map(data, "z.aig")[0]["occ"].shape == (0, 3)
    data, start = zlib_file(b"", nbytes=0, shape=(0,))
    with pytest.raises(MapFileError, match=rf"^z\.aig: layer 'occ': zlib data at byte {start} "
                                           r"ends before the end of its stream \(0 stored bytes, "
                                           r"0 decompressed\)"):
        decode_map(data, "z.aig")


def test_zlib_bomb_allocates_no_more_than_nbytes() -> None:
    # 64 MiB of zeros in ~64 kB: the declared 64 bytes are all the reader may allocate (plus
    # zlib's working chunk), not the 64 MiB the stream expands to.
    compressor = zlib.compressobj(9)
    chunk = bytes(1 << 20)
    stream = b"".join(compressor.compress(chunk) for _ in range(64)) + compressor.flush()
    data, _ = zlib_file(stream, nbytes=64, shape=(16,))
    tracemalloc.start()
    try:
        with pytest.raises(MapFileError, match=r"decompresses to more than nbytes \(64\)"):
            decode_map(data, "bomb.aig")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 4 << 20, peak


def test_zlib_layer_larger_than_one_chunk_round_trips() -> None:
    # Several 1 MiB steps in and out, and a stream that ends exactly at a step boundary.
    rng = np.random.default_rng(3)
    layers = {"noise": rng.integers(0, 256, 3 << 20, dtype=np.uint8),
              "zeros": np.zeros(1 << 21, np.uint8), "step": np.zeros(1 << 20, np.uint8)}
    data = encode_map(layers, {})
    out, _ = decode_map(data, "big.aig")
    for name, arr in layers.items():
        np.testing.assert_array_equal(out[name], arr)
    # Fed to zlib in 1 MiB pieces, the stream is still what zlib.compress writes in one call.
    header_nbytes = struct.unpack_from("<I", data, 12)[0]
    entry = json.loads(data[PRELUDE_NBYTES:PRELUDE_NBYTES + header_nbytes])["layers"][0]
    start = -(-(PRELUDE_NBYTES + header_nbytes) // ALIGNMENT) * ALIGNMENT + entry["offset"]
    assert entry["name"] == "noise"
    assert data[start:start + entry["stored_nbytes"]] == zlib.compress(layers["noise"].tobytes(),
                                                                       ZLIB_LEVEL)
    truncated = zlib.compress(layers["noise"].tobytes(), 1)[:(1 << 20) + 5]
    data, _ = zlib_file(truncated, nbytes=3 << 20, shape=(3 << 20,), dtype="|u1")
    with pytest.raises(MapFileError, match="ends before the end of its stream"):
        decode_map(data, "big.aig")


def test_header_that_is_not_json_or_not_an_object() -> None:
    body = MAGIC + struct.pack("<IIQ", 1, 5, 0) + b"{nope" + bytes(35)
    with pytest.raises(MapFileError, match=r"header at byte 24 is not UTF-8 JSON"):
        decode_map(body + hashlib.sha256(body).digest(), "j.aig")
    body = MAGIC + struct.pack("<IIQ", 1, 2, 0) + b"\xff\xfe" + bytes(38)
    with pytest.raises(MapFileError, match=r"header at byte 24 is not UTF-8 JSON"):
        decode_map(body + hashlib.sha256(body).digest(), "u.aig")
    deep = b"[" * 200_000 + b"]" * 200_000
    body = MAGIC + struct.pack("<IIQ", 1, len(deep), 0) + deep
    body += bytes(-len(body) % ALIGNMENT)
    with pytest.raises(MapFileError, match=r"header at byte 24 is not UTF-8 JSON: RecursionError"):
        decode_map(body + hashlib.sha256(body).digest(), "deep.aig")
    with pytest.raises(MapFileError, match=r"expected an object with a 'layers' list and a 'meta'"):
        decode_map(reseal({"layers": {}, "meta": {}}, b""), "l.aig")
    with pytest.raises(MapFileError, match=r"expected an object with a 'layers' list"):
        decode_map(reseal([1, 2], b""), "l.aig")  # type: ignore[arg-type]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_raise_only_map_file_error(data: bytes) -> None:
    with pytest.raises(MapFileError):
        decode_map(data, "junk")


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), st.integers(0, 2**64 - 1),
       st.binary(max_size=200))
def test_arbitrary_bytes_behind_a_valid_magic_raise_only_map_file_error(
        version: int, header_nbytes: int, payload_nbytes: int, rest: bytes) -> None:
    data = MAGIC + struct.pack("<IIQ", version, header_nbytes, payload_nbytes) + rest
    with pytest.raises(MapFileError):
        decode_map(data, "junk")


@settings(max_examples=200, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=5),
                    lambda kids: st.lists(kids, max_size=3)
                    | st.dictionaries(st.text(max_size=4), kids, max_size=3),
                    max_leaves=12),
       st.binary(max_size=192))
def test_any_sealed_json_header_raises_only_map_file_error_or_decodes(header: object,
                                                                      payload: bytes) -> None:
    data = reseal(header, payload)  # type: ignore[arg-type]
    try:
        layers, meta = decode_map(data, "sealed")
    except MapFileError:
        return
    assert isinstance(layers, dict) and isinstance(meta, dict)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["<f4", "|u1", "<i8", "|b1"]),
       st.lists(st.integers(0, 40), max_size=3), st.integers(0, 300), st.integers(0, 300),
       st.binary(max_size=256) | st.builds(zlib.compress, st.binary(max_size=200)))
def test_zlib_entries_with_any_sizes_and_payload_raise_only_map_file_error(
        dtype: str, shape: list[int], nbytes_delta: int, stored_nbytes: int,
        payload: bytes) -> None:
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    entry = good_entry(codec="zlib", dtype=dtype, shape=shape,
                       nbytes=nbytes if nbytes_delta % 3 else nbytes_delta,
                       stored_nbytes=len(payload) if stored_nbytes % 4 else stored_nbytes)
    data = reseal({"layers": [entry], "meta": {}, "version": 1},
                  payload + bytes(-len(payload) % ALIGNMENT))
    try:
        layers, _ = decode_map(data, "sealed")
    except MapFileError:
        return
    assert layers["occ"].dtype == np.dtype(dtype) and list(layers["occ"].shape) == shape


# ------------------------------------------------------------------ size and speed of real maps

def test_realistic_base_map_compresses_and_round_trips() -> None:
    layers = realistic_base_layers()
    raw = sum(arr.nbytes for arr in layers.values())
    assert raw == 160 * 160 * 200 * 19
    data = encode_map(layers, {})
    # Measured 13.7 % with zlib 1.2.13 at level 1 (docs/map-format.md): 500k random values at
    # random places are most of it; the bound leaves room for other zlib versions.
    assert len(data) < 0.15 * raw, len(data) / raw
    out, _ = decode_map(data, "base.aig")
    for name, arr in layers.items():
        np.testing.assert_array_equal(out[name], arr)
    untouched = realistic_base_layers(touched=0)
    assert len(encode_map(untouched, {})) < 0.01 * raw


# ------------------------------------------------------------------ the docs' numpy-only reader

def doc_reader_source() -> str:
    text = DOC.read_text(encoding="utf-8")
    section = text.split("## Reading a map with numpy alone", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "docs/map-format.md lost its reader code block"
    return match.group(1)


def test_doc_reader_uses_only_numpy_and_the_standard_library() -> None:
    source = doc_reader_source()
    imported = set(re.findall(r"^(?:import|from)\s+(\w+)", source, re.M))
    assert imported <= {"hashlib", "json", "struct", "zlib", "numpy"}, imported
    assert len([line for line in source.splitlines() if line.strip()]) <= 25


@pytest.mark.parametrize("compress", [True, False])
def test_doc_reader_reads_what_encode_map_writes(tmp_path: Path, compress: bool) -> None:
    namespace: dict = {}
    exec(compile(doc_reader_source(), str(DOC), "exec"), namespace)
    layers: dict[str, Any] = sample_layers() | {"scalar": np.float32(1.5),
                                                "none": np.zeros((0, 2), np.uint8)}
    path = tmp_path / "m.aig"
    path.write_bytes(encode_map(layers, SAMPLE_META, compress=compress))
    got, meta = namespace["read_aig"](path)
    assert meta == SAMPLE_META and sorted(got) == sorted(layers)
    for name, arr in layers.items():
        assert got[name].dtype == arr.dtype and got[name].shape == arr.shape
        np.testing.assert_array_equal(got[name], arr)
    bad = bytearray(path.read_bytes())
    bad[PRELUDE_NBYTES + 3] ^= 1
    path.write_bytes(bytes(bad))
    with pytest.raises(ValueError, match="checksum"):
        namespace["read_aig"](path)


# ------------------------------------------------------------------ the real maps

def test_base_and_global_map_round_trip_byte_identically() -> None:
    basemap = pytest.importorskip("aigtool.grid.basemap")
    globalmap = pytest.importorskip("aigtool.grid.globalmap")
    from aigtool.config import GridConfig

    grid = GridConfig(size_xy_m=0.5, height_span_m=0.2, height_below_m=0.1)
    bmap = basemap.BaseMap(grid, center_m=(0.3, -0.2, 0.0))
    with bmap.edit() as c:
        c["occ"][1, 2, 3], c["cred"][1, 2, 3] = 0.9, 0.7
    bmap.project_all()
    layers, meta = bmap.to_layers()
    g_layers, g_meta = bmap.global_map.to_layers()
    data = encode_map(layers | g_layers, meta | g_meta)
    got, got_meta = decode_map(data, "both.aig")
    again = basemap.BaseMap.from_layers(got, got_meta)
    g_again = globalmap.GlobalMap.from_layers(got, got_meta)
    layers2, meta2 = again.to_layers()
    g_layers2, g_meta2 = g_again.to_layers()
    assert encode_map(layers2 | g_layers2, meta2 | g_meta2) == data


# ------------------------------------------------------------------ layers compressed by threads

def test_layers_compressed_by_several_threads_are_the_bytes_of_one(
        monkeypatch: pytest.MonkeyPatch, encode_threads: Any) -> None:
    from aigtool.grid.mapfile import LayerPieces

    layers: dict[str, Any] = dict(realistic_base_layers())
    occ = layers["base/occ"]
    layers["pieces/occ"] = LayerPieces(occ.dtype, occ.shape,
                                       lambda: (occ[i:i + 7] for i in range(0, 160, 7)))
    layers |= sample_layers()
    seen = encode_threads(4)
    many = encode_map(layers, {"k": 1})
    assert len(seen) > 1  # really compressed by several threads
    seen.clear()
    monkeypatch.setattr("aigtool.grid.mapfile._encode_threads", lambda: 1)
    one = encode_map(layers, {"k": 1})
    assert len(seen) == 1
    assert many == one
    out, _ = decode_map(many, "x.aig")
    np.testing.assert_array_equal(out["pieces/occ"], occ)


def test_with_threads_the_first_bad_layer_in_name_order_is_named(
        encode_threads: Any) -> None:
    layers: dict[str, Any] = dict(realistic_base_layers(touched=0))
    layers["a/bad"] = np.array(["x"], dtype=object)
    layers["z/bad"] = np.array(["y"], dtype=object)
    seen = encode_threads(4)
    with pytest.raises(TypeError, match="layer 'a/bad'"):
        encode_map(layers, {})
    assert len(seen) > 1
