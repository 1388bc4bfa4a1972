"""LAURON serial protocol v1: frame codec, streaming decoder and format sniffing.

The wire format is specified in docs/serial-protocol.md; this package is its reference
implementation: :mod:`~aigtool.ingest.serial.wire` (constants, frame types, layouts, CRC),
:mod:`~aigtool.ingest.serial.frames` (typed frames), :mod:`~aigtool.ingest.serial.encode` and
:mod:`~aigtool.ingest.serial.decode`; its public names are importable from the package.

In short, every frame is::

    A5 4C | version u8 | type u8 | length u16 | t_ns i64 | header CRC u16 | payload | frame CRC u16

little-endian, CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0) over the
header bytes 0-13 and over every frame byte before the frame CRC. Robot-to-host frames carry the
joint encoders, the foot forces, the laser and IR ranges (stamped with the head angles) and the
IMU; the host-to-robot direction carries scan requests.

Decoding walks the frames sequentially and builds the records of each frame type with numpy
(:mod:`aigtool.ingest.serial.decode`).
"""

from __future__ import annotations

from aigtool.ingest.serial.decode import (
    DecodeStats,
    StreamDecoder,
    decode_bytes,
    frame_records,
    frame_type_of,
    looks_like_serial,
    quantize_records,
)
from aigtool.ingest.serial.encode import (
    encode_frame,
    encode_raw_frame,
    encode_records,
)
from aigtool.ingest.serial.frames import (
    FootFrame,
    Frame,
    ImuFrame,
    JointFrame,
    RangeFrame,
    ScanRequestFrame,
)
from aigtool.ingest.serial.wire import (
    ACCEL_LSB_MPS2,
    DEFAULT_BAUD,
    FORCE_LSB_N,
    FRAME_CRC_SIZE,
    FRAME_OVERHEAD,
    FRAME_SOURCES,
    GYRO_LSB_RPS,
    HEAD_JOINT_NAMES,
    HEADER_SIZE,
    JOINT_LSB_RAD,
    JOINT_NAMES,
    MAX_PAYLOAD,
    PAYLOAD_SIZES,
    POSITION_LSB_M,
    PROTOCOL_VERSION,
    SYNC,
    FrameType,
    crc16,
)

__all__ = [
    "ACCEL_LSB_MPS2", "DEFAULT_BAUD", "FORCE_LSB_N", "FRAME_CRC_SIZE", "FRAME_OVERHEAD",
    "FRAME_SOURCES", "GYRO_LSB_RPS", "HEADER_SIZE", "HEAD_JOINT_NAMES", "JOINT_LSB_RAD",
    "JOINT_NAMES", "MAX_PAYLOAD", "PAYLOAD_SIZES", "POSITION_LSB_M", "PROTOCOL_VERSION", "SYNC",
    "DecodeStats", "FootFrame", "Frame", "FrameType", "ImuFrame", "JointFrame", "RangeFrame",
    "ScanRequestFrame", "StreamDecoder", "crc16", "decode_bytes", "encode_frame",
    "encode_raw_frame", "encode_records", "frame_records", "frame_type_of",
    "looks_like_serial", "quantize_records",
]
