"""The wire format of LAURON serial protocol v1: constants, frame types, layouts, the CRC.

docs/serial-protocol.md specifies it; the encoder (:mod:`aigtool.ingest.serial.encode`) and the
decoder (:mod:`aigtool.ingest.serial.decode`) share these definitions.
"""

from __future__ import annotations

import binascii
import struct
from enum import IntEnum

import numpy as np

from aigtool.config import LEG_NAMES

SYNC = b"\xa5\x4c"
"""The two sync bytes that open every frame (0xA5, then ASCII 'L' for LAURON)."""

PROTOCOL_VERSION = 1
HEADER_SIZE = 16
"""Sync (2) + version (1) + type (1) + length (2) + t_ns (8) + header CRC (2)."""
FRAME_CRC_SIZE = 2
FRAME_OVERHEAD = HEADER_SIZE + FRAME_CRC_SIZE
MAX_PAYLOAD = 1024
"""Longest payload of any frame of any version; a longer length field is a length error."""
DEFAULT_BAUD = 460800
"""Line rate the protocol budget is made for (8N1; see docs/serial-protocol.md)."""

JOINT_LSB_RAD = 1e-6
FORCE_LSB_N = 1e-3
GYRO_LSB_RPS = 1e-6
ACCEL_LSB_MPS2 = 1e-5
POSITION_LSB_M = 1e-4

JOINT_NAMES: tuple[str, ...] = tuple(
    f"{leg}_{joint}" for leg in LEG_NAMES for joint in ("coxa", "femur", "tibia")
) + ("head_pan", "head_tilt")
"""The 20 joints of an encoder frame, in wire order: legs LF..RR x coxa, femur, tibia; head."""

HEAD_JOINT_NAMES: tuple[str, ...] = ("head_pan", "head_tilt")

CRC_INIT = 0xFFFF
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
UINT32_MAX = 2**32 - 1
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
F32_MAX = float(np.finfo(np.float32).max)


class FrameType(IntEnum):
    """Frame type byte of protocol v1; types >= 0x80 travel host-to-robot."""

    ENCODERS = 0x01
    FEET = 0x02
    LASER = 0x03
    IR = 0x04
    IMU = 0x05
    SCAN_REQUEST = 0x81


PAYLOAD_SIZES: dict[FrameType, int] = {
    FrameType.ENCODERS: 20 * 4,
    FrameType.FEET: 18 * 4,
    FrameType.LASER: 24,
    FrameType.IR: 24,
    FrameType.IMU: 24,
    FrameType.SCAN_REQUEST: 12,
}
"""Exact payload length of every v1 frame type, in bytes."""

FRAME_SOURCES: dict[FrameType, str] = {
    FrameType.ENCODERS: "encoders",
    FrameType.FEET: "feet",
    FrameType.LASER: "laser",
    FrameType.IR: "ir",
    FrameType.IMU: "imu",
    FrameType.SCAN_REQUEST: "scan_request",
}
"""The `source` of the records decoded from each frame type."""

RANGE_TYPES = {"laser": FrameType.LASER, "ir": FrameType.IR}
RANGE_FRAME_IDS = {"laser": "laser_link", "ir": "ir_link"}
IMU_FRAME_ID = "imu_link"

# Header after the sync: version, type, length, t_ns, header CRC.
HDR = struct.Struct("<BBHqH")
U16 = struct.Struct("<H")
I64 = struct.Struct("<q")
SYNC_HDR = struct.Struct("<2sBBHq")
JOINT_PAYLOAD = struct.Struct("<20i")
FOOT_PAYLOAD = struct.Struct("<18i")
IMU_PAYLOAD = struct.Struct("<6i")
RANGE_PAYLOAD = struct.Struct("<ii4f")
SCAN_PAYLOAD = struct.Struct("<iiI")

# Per type byte (v1): expected payload length, -1 for a type v1 does not know.
EXPECTED_LEN = [-1] * 256
for _ft, _n in PAYLOAD_SIZES.items():
    EXPECTED_LEN[_ft] = _n

# Records each v1 frame type decodes to, indexed by type byte.
RECORDS_PER_FRAME = np.zeros(256, dtype=np.int64)
for _ft, _n in {FrameType.ENCODERS: 1, FrameType.FEET: 6, FrameType.LASER: 2, FrameType.IR: 2,
                FrameType.IMU: 1, FrameType.SCAN_REQUEST: 1}.items():
    RECORDS_PER_FRAME[_ft] = _n

RANGE_DTYPE = np.dtype([("pan", "<i4"), ("tilt", "<i4"), ("range", "<f4"), ("min", "<f4"),
                         ("max", "<f4"), ("fov", "<f4")])
SCAN_DTYPE = np.dtype([("x", "<i4"), ("y", "<i4"), ("size", "<u4")])


def crc16(data: bytes | bytearray | memoryview, crc: int = CRC_INIT) -> int:
    """Return the CRC-16/CCITT-FALSE of `data` (poly 0x1021, init 0xFFFF, no reflection).

    Parameters
    ----------
    data : bytes-like
        The bytes to check.
    crc : int
        Running CRC to continue from; the default starts a new CRC.

    Returns
    -------
    int
        The 16-bit CRC; ``crc16(b"123456789") == 0x29B1``.
    """
    # binascii.crc_hqx is the same polynomial, unreflected, in C; its init value is a parameter.
    return binascii.crc_hqx(data, crc)
