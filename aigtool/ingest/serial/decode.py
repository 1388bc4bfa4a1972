"""Decoding of LAURON serial protocol v1: frame bytes -> records, whole or streaming.

Decoding is split in two parts that both :func:`decode_bytes` and :class:`StreamDecoder` share,
so that any chunking of a stream gives the same records and counts: a sequential framing walk
(``bytes.find`` for the sync, ``binascii.crc_hqx`` for the CRCs, C speed per frame) that only
decides once all bytes of a candidate frame are present, and a vectorised numpy pass that turns
the accepted frames of one type into records at once.
"""

from __future__ import annotations

import binascii
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from aigtool.config import LEG_NAMES
from aigtool.errors import IngestError
from aigtool.ingest.records import (
    FootForce,
    Imu,
    JointState,
    Range,
    Record,
    ScanRequest,
    collector_paused,
)
from aigtool.ingest.serial.encode import encode_frame, encode_records
from aigtool.ingest.serial.frames import (
    Frame,
)
from aigtool.ingest.serial.wire import (
    ACCEL_LSB_MPS2,
    CRC_INIT,
    EXPECTED_LEN,
    FORCE_LSB_N,
    FRAME_OVERHEAD,
    FRAME_SOURCES,
    GYRO_LSB_RPS,
    HDR,
    HEAD_JOINT_NAMES,
    HEADER_SIZE,
    I64,
    IMU_FRAME_ID,
    JOINT_LSB_RAD,
    JOINT_NAMES,
    MAX_PAYLOAD,
    POSITION_LSB_M,
    PROTOCOL_VERSION,
    RANGE_DTYPE,
    RANGE_FRAME_IDS,
    RANGE_PAYLOAD,
    RECORDS_PER_FRAME,
    SCAN_DTYPE,
    SCAN_PAYLOAD,
    SYNC,
    U16,
    FrameType,
)

_SOURCE_TYPES = {source: int(ftype) for ftype, source in FRAME_SOURCES.items()}


def frame_type_of(rec: Record) -> int | None:
    """Return the type of the frame a decoded record came from, for the one record that stands
    for its frame (the LF force of a foot frame, the 20-joint JointState of an encoder frame,
    the Range of a laser or IR frame, ...); None for the others and for records of no frame.
    """
    if isinstance(rec, FootForce) and rec.leg != LEG_NAMES[0]:
        return None
    if isinstance(rec, JointState) and rec.source != FRAME_SOURCES[FrameType.ENCODERS]:
        return None  # the head JointState of a range frame
    return _SOURCE_TYPES.get(getattr(rec, "source", ""))


def frame_records(frame: Frame) -> list[Record]:
    """Return the records a typed frame stands for, with the wire's quantisation applied.

    The same records :func:`decode_bytes` yields for ``encode_frame(frame)``.
    """
    records, _ = decode_bytes(encode_frame(frame), "frame_records")
    return records


def quantize_records(records: Iterable[Record]) -> list[Record]:
    """Return `records` as they come out of the serial line: encoded, then decoded.

    A range reading comes back as the head JointState it was stamped with, then the Range.
    """
    out, _ = decode_bytes(encode_records(records), "quantize_records")
    return out


@dataclass
class DecodeStats:
    """What a decoder saw: counts of frames and of everything it skipped.

    After :meth:`StreamDecoder.close`, every byte fed is in a decoded frame, in an unknown
    frame, or counted in `bytes_skipped`.
    """

    bytes_total: int = 0
    """Bytes fed to the decoder."""
    frames_decoded: int = 0
    """Valid frames of a v1 type, turned into records."""
    bytes_skipped: int = 0
    """Bytes outside any valid frame: garbage, damaged frames, a truncated tail."""
    crc_failures: int = 0
    """Frames whose header was valid but whose frame CRC was not."""
    header_crc_failures: int = 0
    """Sync bytes followed by a header with a bad header CRC (damaged header or false sync)."""
    unknown_frames: int = 0
    """Valid frames of a type or protocol version this decoder does not know (skipped whole)."""
    length_errors: int = 0
    """Valid headers whose length is wrong for their v1 type or exceeds MAX_PAYLOAD."""
    truncated_frames: int = 0
    """Frames cut off by the end of the data (counted at close)."""

    @property
    def crc_errors(self) -> int:
        """Return all CRC rejections: frame CRC failures plus header CRC failures."""
        return self.crc_failures + self.header_crc_failures


def _walk(data: bytes, p: int, final: bool, st: DecodeStats,
          positions: list[int], types: list[int]) -> tuple[int, int]:
    """Frame `data` from offset `p`: append accepted v1 frames, count the rest.

    Returns ``(stop, need)``: the offset of the first byte not yet decided, and the length
    `data` must reach before a walk from `stop` can decide more (0 once `final`). A decision on
    a candidate frame is only taken when all its bytes are present, which makes the result
    independent of how the stream was chunked.
    """
    n = len(data)
    find = data.find
    hdr = HDR.unpack_from
    u16 = U16.unpack_from
    crc = binascii.crc_hqx
    init = CRC_INIT
    expected = EXPECTED_LEN
    add_pos = positions.append
    add_type = types.append
    skipped = decoded = 0
    need = 0
    while True:
        q = find(SYNC, p)
        if q < 0:
            # A last 0xA5 may be the first half of a sync whose second byte has not arrived.
            keep = 1 if (not final and n > p and data[n - 1] == 0xA5) else 0
            skipped += n - keep - p
            p = n - keep
            need = 0 if final else n + 1
            break
        skipped += q - p
        p = q
        if p + HEADER_SIZE > n:
            if not final:
                need = p + HEADER_SIZE
                break
            st.truncated_frames += 1
            skipped += 1
            p += 1
            continue
        version, ftype, length, _t_ns, hcrc = hdr(data, p + 2)
        if crc(data[p:p + HEADER_SIZE - 2], init) != hcrc:
            st.header_crc_failures += 1
            skipped += 1
            p += 1
            continue
        exp = expected[ftype] if version == PROTOCOL_VERSION else -1
        if (exp >= 0 and length != exp) or length > MAX_PAYLOAD:
            st.length_errors += 1
            skipped += 1
            p += 1
            continue
        end = p + FRAME_OVERHEAD + length
        if end > n:
            if not final:
                need = end
                break
            st.truncated_frames += 1
            skipped += 1
            p += 1
            continue
        if crc(data[p:end - 2], init) != u16(data, end - 2)[0]:
            st.crc_failures += 1
            skipped += 1
            p += 1
            continue
        if exp >= 0:
            add_pos(p)
            add_type(ftype)
            decoded += 1
        else:
            st.unknown_frames += 1
        p = end
    st.bytes_skipped += skipped
    st.frames_decoded += decoded
    return p, need


def _readonly(a: NDArray[Any]) -> NDArray[np.float64]:
    """Return the float64 array `a` made read-only (the values records share)."""
    a.flags.writeable = False
    return a


def _build(data: bytes, positions: list[int], types: list[int]) -> list[Record]:
    """Return the records of the accepted frames at `positions`, in stream order.

    All frames of one type are decoded at once: their payloads are gathered into an (n, L)
    byte matrix and reinterpreted with numpy; each record then holds a read-only row view.
    """
    if not positions:
        return []
    # Hundreds of thousands of new objects that all stay alive: the cyclic garbage collector
    # would rescan them again and again (half the decode time), and none of them forms a cycle.
    if len(positions) <= _FEW_FRAMES:
        return _build_few(data, positions, types)
    with collector_paused():
        return _build_records(data, positions, types)


_FEW_FRAMES = 24
"""Up to this many frames per chunk (a live stream) are decoded one by one: the per-type
gathering of :func:`_build_records` costs more than it saves on a handful of frames."""


def _counts_i4(data: bytes, offset: int, n: int) -> NDArray[np.int32]:
    return np.frombuffer(data, dtype="<i4", count=n, offset=offset)


def _build_few(data: bytes, positions: list[int], types: list[int]) -> list[Record]:
    """Return the same records as :func:`_build_records`, decoding frame by frame."""
    out: list[Record] = []
    for p, ftype in zip(positions, types, strict=True):
        t = I64.unpack_from(data, p + 6)[0]
        q = p + HEADER_SIZE
        source = FRAME_SOURCES[FrameType(ftype)]
        if ftype == FrameType.ENCODERS:
            out.append(JointState(t, JOINT_NAMES, _readonly(_counts_i4(data, q, 20)
                                                            * JOINT_LSB_RAD), source))
        elif ftype == FrameType.FEET:
            force = _readonly(_counts_i4(data, q, 18).reshape(6, 3) * FORCE_LSB_N)
            for j, leg in enumerate(LEG_NAMES):
                out.append(FootForce(t, leg, force[j], source))
        elif ftype in (FrameType.LASER, FrameType.IR):
            pan, tilt, r, lo, hi, fov = RANGE_PAYLOAD.unpack_from(data, q)
            angles = _readonly(np.array([pan, tilt], dtype=np.int32) * JOINT_LSB_RAD)
            out.append(JointState(t, HEAD_JOINT_NAMES, angles, source))
            out.append(Range(t, source, RANGE_FRAME_IDS[source], r, lo, hi, fov, source))
        elif ftype == FrameType.IMU:
            counts = _counts_i4(data, q, 6)
            out.append(Imu(t, IMU_FRAME_ID, None, _readonly(counts[:3] * GYRO_LSB_RPS),
                           _readonly(counts[3:] * ACCEL_LSB_MPS2), source))
        else:  # FrameType.SCAN_REQUEST, the only other type _walk accepts
            x, y, size = SCAN_PAYLOAD.unpack_from(data, q)
            center = _readonly(np.array([x, y], dtype=np.int32) * POSITION_LSB_M)
            out.append(ScanRequest(t, center, float(np.uint32(size) * POSITION_LSB_M), source))
    return out


def _build_records(data: bytes, positions: list[int], types: list[int]) -> list[Record]:
    buf = np.frombuffer(data, dtype=np.uint8)
    pos = np.asarray(positions, dtype=np.int64)
    typ = np.asarray(types, dtype=np.int64)
    per_frame = RECORDS_PER_FRAME[typ]
    first = np.cumsum(per_frame) - per_frame  # index of each frame's first record in the output
    out: list[Record | None] = [None] * int(per_frame.sum())
    t_all = sliding_window_view(buf, 8)[pos + 6].view("<i8").ravel()

    for ftype in sorted(set(typ.tolist())):  # np.unique would import numpy.ma (info)
        sel = typ == ftype
        p = pos[sel]
        t = t_all[sel].tolist()
        slots = first[sel].tolist()
        raw = sliding_window_view(buf, EXPECTED_LEN[ftype])[p + HEADER_SIZE]  # (k, L) copy
        source = FRAME_SOURCES[FrameType(ftype)]
        if ftype == FrameType.ENCODERS:
            pos_rad = _readonly(raw.view("<i4") * JOINT_LSB_RAD)
            for s, ti, row in zip(slots, t, pos_rad, strict=True):
                out[s] = JointState(ti, JOINT_NAMES, row, source)
        elif ftype == FrameType.FEET:
            force = _readonly(raw.view("<i4").reshape(-1, 3) * FORCE_LSB_N)
            rows = iter(force)
            for s, ti in zip(slots, t, strict=True):
                for j, leg in enumerate(LEG_NAMES):
                    out[s + j] = FootForce(ti, leg, next(rows), source)
        elif ftype in (FrameType.LASER, FrameType.IR):
            f = raw.view(RANGE_DTYPE).ravel()
            angles = _readonly(np.stack([f["pan"], f["tilt"]], axis=1) * JOINT_LSB_RAD)
            vals = zip(f["range"].tolist(), f["min"].tolist(), f["max"].tolist(),
                       f["fov"].tolist(), strict=True)
            frame_id = RANGE_FRAME_IDS[source]
            for s, ti, ang, (r, lo, hi, fov) in zip(slots, t, angles, vals, strict=True):
                out[s] = JointState(ti, HEAD_JOINT_NAMES, ang, source)
                out[s + 1] = Range(ti, source, frame_id, r, lo, hi, fov, source)
        elif ftype == FrameType.IMU:
            counts = raw.view("<i4")
            gyro = _readonly(counts[:, :3] * GYRO_LSB_RPS)
            acc = _readonly(counts[:, 3:] * ACCEL_LSB_MPS2)
            for s, ti, g, a in zip(slots, t, gyro, acc, strict=True):
                out[s] = Imu(ti, IMU_FRAME_ID, None, g, a, source)
        else:  # FrameType.SCAN_REQUEST, the only other type _walk accepts
            f = raw.view(SCAN_DTYPE).ravel()
            center = _readonly(np.stack([f["x"], f["y"]], axis=1) * POSITION_LSB_M)
            size = (f["size"] * POSITION_LSB_M).tolist()
            for s, ti, c, sz in zip(slots, t, center, size, strict=True):
                out[s] = ScanRequest(ti, c, sz, source)
    return out  # type: ignore[return-value]  # every slot is filled: per_frame counts them


class StreamDecoder:
    """Incremental decoder of a serial byte stream, for any chunking of it.

    Parameters
    ----------
    name : str
        What the stream is (a file or port name), for error messages.
    columns : bool
        Give the records of a block of many frames as a
        :class:`~aigtool.ingest.table.RecordTable` of columns
        (:func:`aigtool.ingest.serial.columns.build_table`: a capture read whole) rather than
        a list (a live stream).

    Notes
    -----
    Resynchronisation: after garbage, a bad header CRC, a bad length or a bad frame CRC, the
    search for the next sync resumes at the byte after the rejected sync. Nothing but
    :class:`IngestError` is raised, and only for misuse (feeding a closed decoder or a non-bytes
    chunk); everything wrong with the bytes is counted in :attr:`stats`.
    """

    def __init__(self, name: str = "<stream>", *, columns: bool = False) -> None:
        self.name = name
        self._columns = columns
        self._pending = bytearray()
        self._need = 0
        self._closed = False
        self._stats = DecodeStats()

    @property
    def stats(self) -> DecodeStats:
        """Return the counts so far (final once :meth:`close` has been called)."""
        return self._stats

    def _run(self, chunk: bytes | bytearray | memoryview, final: bool) -> Sequence[Record]:
        if self._closed:
            raise IngestError(f"{self.name}: decoder already closed after byte "
                              f"{self._stats.bytes_total}; cannot take more data")
        try:
            # memoryview() first: bytes(5) would silently make five zero bytes.
            new = chunk if isinstance(chunk, bytes) else memoryview(chunk).tobytes()
        except TypeError:
            raise IngestError(f"{self.name}: expected a bytes-like chunk, got "
                              f"{type(chunk).__name__}") from None
        self._stats.bytes_total += len(new)
        if self._pending:
            self._pending += new
            if not final and len(self._pending) < self._need:
                return []
            data = bytes(self._pending)
        elif not final and len(new) < self._need:
            self._pending += new
            return []
        else:
            data = new
        positions: list[int] = []
        types: list[int] = []
        stop, need = _walk(data, 0, final, self._stats, positions, types)
        records: Sequence[Record]
        if self._columns and len(positions) > _FEW_FRAMES:
            from aigtool.ingest.serial.columns import build_table

            records = build_table(data, positions, types)
        else:
            records = _build(data, positions, types)
        self._pending = bytearray(data[stop:])
        self._need = max(need - stop, 0)
        return records

    def feed(self, chunk: bytes | bytearray | memoryview) -> Sequence[Record]:
        """Return the records completed by `chunk` (possibly none), in stream order."""
        return self._run(chunk, final=False)

    def close(self) -> Sequence[Record]:
        """Return the records left in the buffered tail and finish the counts.

        A frame cut off by the end of the stream counts in ``stats.truncated_frames`` and its
        bytes in ``stats.bytes_skipped``. The decoder takes no data afterwards.
        """
        records = self._run(b"", final=True)
        self._closed = True
        return records


def decode_bytes(data: bytes | bytearray | memoryview,
                 name: str = "<bytes>") -> tuple[list[Record], DecodeStats]:
    """Return the records of a whole serial capture and the decoder's counts.

    Parameters
    ----------
    data : bytes-like
        The capture, from its first byte (it may begin and end mid-frame).
    name : str
        The capture's file name, for error messages.

    Returns
    -------
    records : list of Record
        In stream order; ``t_ns`` is the frame's robot timestamp.
    stats : DecodeStats
        Frames decoded and everything skipped.
    """
    dec = StreamDecoder(name)
    records = list(dec.feed(data))
    records.extend(dec.close())
    return records, dec.stats


def looks_like_serial(head: bytes | bytearray | memoryview) -> bool:
    """Return True if `head` (the first bytes of a file) holds a valid serial frame header.

    Any protocol version counts, so that a newer capture is recognised (and its frames counted
    as unknown) instead of being reported as an unknown format. The capture may begin
    mid-frame: the first sync whose header CRC is valid, and whose frame CRC is valid if the
    frame ends within `head`, decides. A few kilobytes of head are plenty.
    """
    try:
        data = bytes(head)
    except TypeError:
        return False
    n = len(data)
    p = data.find(SYNC)
    while 0 <= p and p + HEADER_SIZE <= n:
        length, hcrc = struct.unpack_from("<H8xH", data, p + 4)
        if binascii.crc_hqx(data[p:p + HEADER_SIZE - 2], CRC_INIT) == hcrc:
            end = p + FRAME_OVERHEAD + length
            if length <= MAX_PAYLOAD and (
                    end > n
                    or binascii.crc_hqx(data[p:end - 2], CRC_INIT)
                    == U16.unpack_from(data, end - 2)[0]):
                return True
        p = data.find(SYNC, p + 1)
    return False
