"""The `.aig` map-file encoding: named numeric layers plus a JSON meta dict, bytes in, bytes out.

Layout (all integers little-endian; docs/map-format.md gives it byte by byte and a reader that
needs only numpy and the standard library)::

    offset  size  field
    0       8     magic  b"\\x89AIG\\r\\n\\x1a\\n"
    8       4     uint32 format version (FORMAT_VERSION)
    12      4     uint32 header_nbytes: length of the UTF-8 JSON header
    16      8     uint64 payload_nbytes: length of the layer payload
    24      H     header: canonical JSON {"layers": [...], "meta": {...}, "version": 1}
    ...     pad   zero bytes up to the next multiple of ALIGNMENT (data_start)
    data_start    payload: each layer's stored bytes at data_start + layer offset: its C-order
                  bytes as they are (codec "raw") or as one zlib stream (codec "zlib")
    ...     32    SHA-256 of every byte before it

The magic and the version field (bytes 0-11) keep their meaning in every future version, so
that a reader can always tell "not a map file" from "a map file newer than me".

This module does no file I/O (``aigtool.report.files`` reads and writes the files).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from aigtool.errors import MapFileError

FORMAT_VERSION = 1
"""The version this module writes; it reads every version up to this one."""

MAGIC = b"\x89AIG\r\n\x1a\n"
"""File signature. Like PNG's: the high byte catches 7-bit transfers, CR LF and LF catch newline
translation, and 0x1A stops a DOS ``type``."""

ALIGNMENT = 64
"""Payload start and every layer offset are multiples of this, so np.frombuffer views are
aligned for any dtype (and for cache lines / SIMD loads)."""

_PRELUDE = struct.Struct("<8sIIQ")
PRELUDE_NBYTES = _PRELUDE.size  # 24
DIGEST_NBYTES = 32

# Little-endian numeric dtypes only: they are what numpy.frombuffer reads on every platform
# without a byte-order surprise. Bool and one-byte types carry "|" (no byte order).
_ALLOWED_DTYPES = frozenset(
    ["|b1", "|u1", "|i1", "<u2", "<i2", "<u4", "<i4", "<u8", "<i8", "<f2", "<f4", "<f8"]
)

# Header sanity bound: far larger than any real header (a few kB), small enough that a corrupt
# length field cannot make us slice gigabytes before the checksum is known.
_MAX_HEADER_NBYTES = 64 * 1024 * 1024

_MAX_NDIM = 32  # numpy's limit was 32 until numpy 2.0; no map layer comes near it

_LAYER_KEYS = ("codec", "dtype", "name", "nbytes", "offset", "shape", "stored_nbytes")

CODECS = ("raw", "zlib")
"""How a layer's bytes are stored: as they are, or as one zlib (RFC 1950) stream."""

ZLIB_LEVEL = 1
"""The one zlib level the writer uses, so that the bytes are deterministic (for one zlib build).
Level 1, not zlib's default 6: on a realistic base map (docs/map-format.md) level 6 takes 2.6x
as long to encode (2.2 s instead of 0.84 s) for a file only 16 % smaller, far over the ~1 s
encode + decode budget; decoding speed hardly depends on the level."""

_CHUNK = 1 << 20
"""Bytes fed to or taken from zlib per call, so that (de)compression never holds more than one
extra chunk besides the arrays and the file."""

ENCODE_THREADS_MAX = 4
"""At most this many threads compress the layers of one file at once (one layer per thread)."""

_PARALLEL_MIN_NBYTES = 8 * 2**20
"""Layers of fewer bytes than this in all are compressed in the calling thread alone."""

_ZLIB_MAX_RATIO = 1032
"""No deflate stream decodes to more than 1032 bytes per stored byte (a 258-byte match per two
bits), so a larger nbytes is corrupt and is refused before anything is allocated."""


def _align(n: int) -> int:
    return -(-n // ALIGNMENT) * ALIGNMENT


def _canonical_json(obj: Any) -> bytes:
    # Sorted keys, no whitespace, no NaN/Infinity (not JSON; other readers reject them), ASCII
    # escapes so the bytes do not depend on how a string happens to be normalised on output.
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode("ascii")


def _le_array(name: str, array: npt.ArrayLike) -> np.ndarray:
    arr = np.asarray(array)
    if arr.dtype.kind not in "biuf":
        raise TypeError(f"layer {name!r}: dtype {arr.dtype} is not a boolean, integer or float "
                        "type; a map layer must be numeric")
    # newbyteorder("<") maps native and big-endian to little-endian and leaves one-byte types
    # ("|") alone; astype byte-swaps and unrolls to C order only when needed, and unlike
    # ascontiguousarray it keeps 0-d arrays 0-d.
    return arr.astype(arr.dtype.newbyteorder("<"), order="C", copy=False)


class LayerPieces:
    """A layer whose C-order data is produced piece by piece when the map is written.

    `pieces` returns, each time it is called, arrays of `dtype` whose C-order bytes, one after
    the other, are the layer's (e.g. a few planes of a large 3D layer at a time), so that
    :func:`encode_map` holds one piece instead of the whole layer; the file's bytes are those
    of the whole array. ``np.asarray`` (and :meth:`tobytes`) joins the pieces.

    Parameters
    ----------
    dtype : numpy dtype
        Of every piece.
    shape : tuple of int
        Of the whole layer.
    pieces : callable
        Returns an iterable of the pieces, in order.
    """

    def __init__(self, dtype: Any, shape: tuple[int, ...],
                 pieces: Callable[[], Iterable[np.ndarray]]) -> None:
        self.dtype = np.dtype(dtype)
        self.shape = tuple(int(n) for n in shape)
        self.pieces = pieces

    @property
    def nbytes(self) -> int:
        """Return the bytes of the whole layer."""
        return math.prod(self.shape) * self.dtype.itemsize

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = np.empty(self.shape, dtype=self.dtype)
        flat = out.reshape(-1)
        pos = 0
        for piece in self.pieces():
            p = np.asarray(piece, dtype=self.dtype).reshape(-1)
            flat[pos:pos + p.size] = p
            pos += p.size
        if pos != flat.size:
            raise ValueError(f"the pieces hold {pos} values, the layer's shape {self.shape}")
        return out if dtype is None else out.astype(dtype)

    def tobytes(self) -> bytes:
        """Return the layer's C-order bytes (all pieces joined)."""
        return np.asarray(self).tobytes()


def _deflate(data: memoryview, compressor: Any = None) -> list[bytes]:
    # Streamed in chunks of a zero-copy view: nothing but the compressed output is allocated.
    # The result equals zlib.compress(data, ZLIB_LEVEL) (zlib's output does not depend on how
    # its input is split when nothing is flushed in between; tested). With a `compressor`
    # given, `data` is one piece of a longer stream and nothing is flushed.
    last = compressor is None
    if compressor is None:
        compressor = zlib.compressobj(ZLIB_LEVEL)
    parts = [compressor.compress(data[i:i + _CHUNK]) for i in range(0, len(data), _CHUNK)]
    if last:
        parts.append(compressor.flush())
    return [part for part in parts if part]


def _stored(name: str, value: Any, compress: bool
            ) -> tuple[str, tuple[int, ...], int, list[bytes | memoryview]]:
    """Return the dtype string, shape, nbytes and stored parts of one layer."""
    if isinstance(value, LayerPieces):
        dtype = _le_array(name, np.empty(0, value.dtype)).dtype
        parts: list[bytes | memoryview] = []
        compressor = zlib.compressobj(ZLIB_LEVEL) if compress else None
        for piece in value.pieces():
            arr = np.asarray(piece, dtype=dtype).reshape(-1)
            if compressor is not None:
                parts.extend(_deflate(memoryview(arr.view(np.uint8).data), compressor))
            else:
                parts.append(arr.tobytes())
        if compressor is not None:
            parts.append(compressor.flush())
        return dtype.str, value.shape, value.nbytes, [part for part in parts if part]
    arr = _le_array(name, value)
    # reshape(-1) is a view of the C-ordered array (and makes 0-d arrays 1-d).
    view = memoryview(arr.reshape(-1).view(np.uint8).data)
    return arr.dtype.str, arr.shape, arr.nbytes, (list(_deflate(view)) if compress else [view])


def _encode_threads() -> int:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(ENCODE_THREADS_MAX, cores or 1))


def _stored_layers(layers: Mapping[str, Any], names: list[str], compress: bool
                   ) -> list[tuple[str, tuple[int, ...], int, list[bytes | memoryview]]]:
    """Return :func:`_stored` of each of `names`, in that order.

    Compressed layers of :data:`_PARALLEL_MIN_NBYTES` or more in all are compressed by a few
    threads at once, one layer each, the largest first: zlib and the base map's unrolling
    (:class:`LayerPieces`) release the GIL, and each layer is its own zlib stream, so the bytes
    are those of one thread (tested). The first error in `names` order is raised.
    """
    values = [layers[name] for name in names]
    sizes = [int(getattr(v, "nbytes", 0) or 0) for v in values]
    threads = min(_encode_threads(), len(names))
    if not compress or threads < 2 or sum(sizes) < _PARALLEL_MIN_NBYTES:
        return [_stored(name, v, compress) for name, v in zip(names, values, strict=True)]
    from concurrent.futures import ThreadPoolExecutor

    ex = ThreadPoolExecutor(threads, thread_name_prefix="aigtool-encode")
    try:
        order = sorted(range(len(names)), key=lambda i: -sizes[i])
        futures = {i: ex.submit(_stored, names[i], values[i], compress) for i in order}
        return [futures[i].result() for i in range(len(names))]
    finally:  # an error or Ctrl-C: the layers not started yet are not compressed at all
        ex.shutdown(wait=True, cancel_futures=True)


def encode_map(layers: Mapping[str, npt.ArrayLike], meta: Mapping[str, Any], *,
               compress: bool = True) -> bytes:
    """Return the `.aig` bytes of `layers` and `meta`; equal inputs give equal bytes.

    Parameters
    ----------
    layers : mapping of str to array_like
        Named numeric arrays of any shape and any boolean, integer or float dtype (units and
        frame are the producer's; the names and their meaning are listed in docs/map-format.md).
        Stored in C order, little-endian, sorted by name; big-endian input is byte-swapped. A
        :class:`LayerPieces` is written piece by piece, the same bytes as its whole array.
    meta : mapping
        JSON-able dict (geometry, provenance, ...). Stored as canonical JSON (sorted keys);
        tuples come back as lists. Floats must be finite.
    compress : bool, optional
        Store every layer as a zlib stream (level :data:`ZLIB_LEVEL`; codec ``"zlib"``), the
        default, or as its raw bytes (codec ``"raw"``). Either way the bytes are deterministic:
        raw files everywhere, zlib files for one zlib version (docs/map-format.md).

    Returns
    -------
    bytes
        The complete file contents, ending in the SHA-256 of everything before it.

    Raises
    ------
    TypeError
        A layer name is not a non-empty str, a layer is not numeric, or `meta` is not JSON-able.
    ValueError
        `meta` holds a non-finite float.
    """
    names = list(layers)
    for name in names:
        if not isinstance(name, str) or not name:
            raise TypeError(f"layer names must be non-empty strings, got {name!r}")
    entries: list[dict[str, Any]] = []
    stored: list[list[bytes | memoryview]] = []
    offset = 0
    names.sort()
    for name, (dtype_str, shape, nbytes, parts) in zip(
            names, _stored_layers(layers, names, compress), strict=True):
        stored_nbytes = sum(len(part) for part in parts)
        entries.append({"codec": "zlib" if compress else "raw", "dtype": dtype_str,
                        "name": name, "nbytes": nbytes, "offset": offset,
                        "shape": list(shape), "stored_nbytes": stored_nbytes})
        stored.append(parts)
        offset = _align(offset + stored_nbytes)
    payload_nbytes = offset
    try:
        header = _canonical_json({"layers": entries, "meta": dict(meta),
                                  "version": FORMAT_VERSION})
    except TypeError as exc:
        raise TypeError(f"map meta is not JSON-able: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"map meta holds a value JSON cannot store: {exc}") from None
    data_start = _align(PRELUDE_NBYTES + len(header))
    # Joined from zero-copy views of the arrays (raw) or the compressed chunks (zlib), so the
    # peak memory is one copy of the file besides the input.
    chunks: list[bytes | memoryview] = [
        _PRELUDE.pack(MAGIC, FORMAT_VERSION, len(header), payload_nbytes),
        header,
        bytes(data_start - PRELUDE_NBYTES - len(header)),
    ]
    for entry, parts in zip(entries, stored, strict=True):
        chunks.extend(parts)
        end = entry["offset"] + entry["stored_nbytes"]
        chunks.append(bytes(_align(end) - end))
    sha = hashlib.sha256()
    for chunk in chunks:
        sha.update(chunk)
    chunks.append(sha.digest())
    return b"".join(chunks)


def _layer_from_entry(name: str, index: int, entry: Any, payload_nbytes: int,
                      data_start: int
                      ) -> tuple[str, str, np.dtype[Any], tuple[int, ...], int, int, int]:
    where = f"{name}: header layer #{index}"
    if not isinstance(entry, dict) or sorted(entry) != list(_LAYER_KEYS):
        raise MapFileError(f"{where}: expected an object with keys {', '.join(_LAYER_KEYS)}, "
                           f"found {entry!r:.80}")
    lname = entry["name"]
    if not isinstance(lname, str) or not lname:
        raise MapFileError(f"{where}: expected a non-empty string name, found {lname!r:.80}")
    where = f"{name}: layer {lname!r}"
    dtype_str = entry["dtype"]
    if not isinstance(dtype_str, str) or dtype_str not in _ALLOWED_DTYPES:
        raise MapFileError(f"{where}: expected a little-endian numeric dtype "
                           f"({', '.join(sorted(_ALLOWED_DTYPES))}), found {dtype_str!r:.40}")
    dtype = np.dtype(dtype_str)
    shape = entry["shape"]
    if (not isinstance(shape, list) or len(shape) > _MAX_NDIM
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                       for s in shape)):
        raise MapFileError(f"{where}: expected shape as a list of at most {_MAX_NDIM} "
                           f"non-negative integers, "
                           f"found {shape!r:.80}")
    ints = [entry["offset"], entry["nbytes"], entry["stored_nbytes"]]
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in ints):
        raise MapFileError(f"{where}: expected non-negative integer offset, nbytes and "
                           f"stored_nbytes, found offset={entry['offset']!r:.40}, "
                           f"nbytes={entry['nbytes']!r:.40}, "
                           f"stored_nbytes={entry['stored_nbytes']!r:.40}")
    offset, nbytes, stored_nbytes = ints
    expected = math.prod(shape) * dtype.itemsize
    if nbytes != expected:
        raise MapFileError(f"{where}: nbytes is {nbytes}, expected {expected} for shape "
                           f"{tuple(shape)} of {dtype_str}")
    codec = entry["codec"]
    if not isinstance(codec, str) or codec not in CODECS:
        raise MapFileError(f"{where}: unknown codec {codec!r:.40}, expected one of "
                           f"{', '.join(CODECS)}")
    if codec == "raw" and stored_nbytes != nbytes:
        raise MapFileError(f"{where}: stored_nbytes is {stored_nbytes}, expected nbytes "
                           f"({nbytes}) for codec raw")
    if codec == "zlib" and nbytes > _ZLIB_MAX_RATIO * stored_nbytes:
        raise MapFileError(f"{where}: nbytes is {nbytes}, more than {stored_nbytes} stored zlib "
                           f"bytes can decompress to (at most {_ZLIB_MAX_RATIO}x)")
    if offset % ALIGNMENT:
        raise MapFileError(f"{where}: offset {offset} is not a multiple of {ALIGNMENT}")
    if offset + stored_nbytes > payload_nbytes:
        raise MapFileError(f"{where}: stored bytes {data_start + offset}.."
                           f"{data_start + offset + stored_nbytes} run past the payload end at "
                           f"byte {data_start + payload_nbytes}")
    return lname, codec, dtype, tuple(shape), offset, nbytes, stored_nbytes


def _inflate(stored: memoryview, nbytes: int, where: str, start: int) -> np.ndarray:
    """Return the `nbytes` bytes the zlib stream `stored` holds, as a new uint8 array.

    Decompresses chunk by chunk into one preallocated array, never asking zlib for more than the
    bytes still missing plus one: a corrupt or malicious stream cannot allocate more than nbytes
    (plus a chunk), however much it would expand to.
    """
    try:
        out = np.empty(nbytes, dtype=np.uint8)
    except MemoryError:
        raise MapFileError(f"{where}: cannot allocate nbytes ({nbytes}) bytes to decompress "
                           "into") from None
    inflater = zlib.decompressobj()
    pos = 0
    consumed = 0  # input bytes handed to zlib
    try:
        while consumed < len(stored) and not inflater.eof:
            tail: bytes | memoryview = stored[consumed:consumed + _CHUNK]
            consumed += len(tail)
            while True:
                limit = min(_CHUNK, nbytes - pos + 1)
                piece = inflater.decompress(tail, limit)
                if len(piece) > nbytes - pos:
                    raise MapFileError(f"{where}: zlib data at byte {start} decompresses to more "
                                       f"than nbytes ({nbytes}) bytes")
                out[pos:pos + len(piece)] = np.frombuffer(piece, dtype=np.uint8)
                pos += len(piece)
                tail = inflater.unconsumed_tail
                if inflater.eof or (not tail and len(piece) < limit):
                    break
    except zlib.error as exc:
        raise MapFileError(f"{where}: zlib data at byte {start} does not decompress: "
                           f"{exc}") from None
    if not inflater.eof:
        raise MapFileError(f"{where}: zlib data at byte {start} ends before the end of its "
                           f"stream ({len(stored)} stored bytes, {pos} decompressed)")
    extra = len(inflater.unused_data) + len(stored) - consumed
    if extra:
        raise MapFileError(f"{where}: {extra} unexpected bytes after the zlib stream in its "
                           f"{len(stored)} stored bytes at byte {start}")
    if pos != nbytes:
        raise MapFileError(f"{where}: zlib data at byte {start} decompresses to {pos} bytes, "
                           f"expected nbytes ({nbytes})")
    return out


def decode_map(data: bytes, name: str) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Return the layers and meta dict stored in the `.aig` bytes `data`.

    Parameters
    ----------
    data : bytes
        Complete file contents (bytes, bytearray or memoryview).
    name : str
        What to call the data in error messages (normally the file path).

    Returns
    -------
    layers : dict of str to numpy.ndarray
        Each layer as a new writeable C-contiguous array with the stored dtype and shape, keys
        in sorted order.
    meta : dict
        The meta dict as stored (JSON types: lists, not tuples).

    Raises
    ------
    MapFileError
        The data is not a map file, is truncated or corrupt (including a zlib layer that does
        not decompress to exactly its nbytes), or has a newer format version. The message
        names `name`, the byte offset or layer, what was expected and what was found.
    """
    buf = memoryview(data).cast("B")
    header_nbytes, payload_nbytes, data_start = _check_frame(buf, name)
    header = _read_header(buf, name, header_nbytes)
    # Every entry is checked before any layer is decompressed.
    entries = [_layer_from_entry(name, index, entry, payload_nbytes, data_start)
               for index, entry in enumerate(header["layers"])]
    seen: set[str] = set()
    prev_end = 0
    for lname, _, _, _, offset, _, stored_nbytes in entries:
        if lname in seen:
            raise MapFileError(f"{name}: layer {lname!r} appears twice in the header")
        if offset < prev_end:
            raise MapFileError(f"{name}: layer {lname!r} at payload offset {offset} overlaps "
                               f"the previous layer, which ends at {prev_end}")
        seen.add(lname)
        prev_end = offset + stored_nbytes
    layers: dict[str, np.ndarray] = {}
    for lname, codec, dtype, shape, offset, nbytes, stored_nbytes in entries:
        start = data_start + offset
        layer_bytes = buf[start:start + stored_nbytes]
        if codec == "zlib":
            flat = _inflate(layer_bytes, nbytes, f"{name}: layer {lname!r}", start)
        else:
            flat = np.frombuffer(layer_bytes, dtype=np.uint8).copy()
        try:
            arr = flat.view(dtype).reshape(shape)
        except (ValueError, OverflowError) as exc:
            # e.g. a zero-size shape with a dimension numpy cannot represent
            raise MapFileError(f"{name}: layer {lname!r}: shape {shape} is not a valid array "
                               f"shape: {exc}") from None
        layers[lname] = arr
    return dict(sorted(layers.items())), header["meta"]


def _check_frame(buf: memoryview, name: str) -> tuple[int, int, int]:
    """Return (header bytes, payload bytes, payload start) after checking prelude and digest."""
    size = len(buf)
    if size == 0:
        raise MapFileError(f"{name}: empty file, expected an aigtool map (.aig)")
    head = bytes(buf[:len(MAGIC)])
    if head != MAGIC[:len(head)]:
        raise MapFileError(f"{name}: not an aigtool map file: expected magic {MAGIC!r} at "
                           f"byte 0, found {head!r}")
    if size < PRELUDE_NBYTES:
        raise MapFileError(f"{name}: truncated at byte {size}: the prelude (magic, version, "
                           f"lengths) needs {PRELUDE_NBYTES} bytes")
    _, version, header_nbytes, payload_nbytes = _PRELUDE.unpack_from(buf, 0)
    if version > FORMAT_VERSION:
        raise MapFileError(f"{name}: map format version {version} at byte 8 is newer than this "
                           f"aigtool reads (up to {FORMAT_VERSION}); upgrade aigtool")
    if version < 1:
        raise MapFileError(f"{name}: invalid map format version {version} at byte 8, expected "
                           f"1..{FORMAT_VERSION}")
    if header_nbytes > _MAX_HEADER_NBYTES:
        raise MapFileError(f"{name}: header length {header_nbytes} at byte 12 exceeds "
                           f"{_MAX_HEADER_NBYTES}; the file is corrupt")
    data_start = _align(PRELUDE_NBYTES + header_nbytes)
    expected_size = data_start + payload_nbytes + DIGEST_NBYTES
    if size < expected_size:
        raise MapFileError(f"{name}: truncated at byte {size}: the prelude declares "
                           f"{header_nbytes} header and {payload_nbytes} payload bytes, so "
                           f"expected {expected_size} bytes")
    if size > expected_size:
        raise MapFileError(f"{name}: {size - expected_size} unexpected bytes after byte "
                           f"{expected_size}, the end the prelude declares")
    end = size - DIGEST_NBYTES
    digest = hashlib.sha256(buf[:end]).digest()
    stored = bytes(buf[end:])
    if digest != stored:
        raise MapFileError(f"{name}: checksum mismatch: SHA-256 of bytes 0..{end} is "
                           f"{digest.hex()[:16]}..., the digest at byte {end} says "
                           f"{stored.hex()[:16]}...; the file is corrupt")
    return header_nbytes, payload_nbytes, data_start


def _read_header(buf: memoryview, name: str, header_nbytes: int) -> dict[str, Any]:
    """Return the JSON header (an object with a 'layers' list and a 'meta' object)."""
    # Past the checksum the bytes are what a writer produced; the checks below guard against a
    # faulty or foreign writer, so that a bad file still ends in MapFileError.
    try:
        header = json.loads(bytes(buf[PRELUDE_NBYTES:PRELUDE_NBYTES + header_nbytes])
                            .decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        # RecursionError: absurdly nested JSON, which json.loads cannot parse
        raise MapFileError(f"{name}: header at byte {PRELUDE_NBYTES} is not UTF-8 JSON: "
                           f"{type(exc).__name__}: {exc}") from None
    if not isinstance(header, dict) or not isinstance(header.get("layers"), list) \
            or not isinstance(header.get("meta"), dict):
        raise MapFileError(f"{name}: header at byte {PRELUDE_NBYTES}: expected an object with "
                           f"a 'layers' list and a 'meta' object, found {str(header)[:80]}")
    return header
