"""The messages the device publishes, serialized by hand (pure: no rclpy import here).

CDR little endian after a 4-byte encapsulation header, alignment counted from the end of that
header, as rmw_fastrtps serializes: :class:`JointStateBytes` (sensor_msgs/JointState for fixed
joint names), :func:`float64_bytes` (std_msgs/Float64) and :func:`clock_bytes`
(rosgraph_msgs/Clock, read back by :func:`clock_ns`); :func:`float64_value` reads a
std_msgs/Float64 (a command taken raw and read so costs a third of one taken as a message).
A layout is built once; each message packs its stamp and its doubles into it. Converting a
Python message costs several times more per publish than this (bench/bench_actuator.py).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

#: The encapsulation header: CDR, little endian.
CDR_LE = b"\x00\x01\x00\x00"
#: The arrays of sensor_msgs/JointState after its names, in their order.
JOINT_FIELDS = ("position", "velocity", "effort")
_STAMP = struct.Struct("<iI")
_DOUBLE = struct.Struct("<d")


def _align(payload: bytearray, size: int) -> None:
    payload.extend(bytes(-len(payload) % size))


def _string(payload: bytearray, text: str) -> None:
    data = text.encode() + b"\0"
    _align(payload, 4)
    payload.extend(struct.pack("<I", len(data)) + data)


class JointStateBytes:
    """sensor_msgs/JointState for the joints ``names`` (frame_id empty): the arrays of
    ``fields`` hold one double per joint, the others are empty."""

    def __init__(self, names: Sequence[str], fields: Sequence[str] = JOINT_FIELDS):
        unknown = set(fields) - set(JOINT_FIELDS)
        if unknown:
            raise ValueError(f"fields: {sorted(unknown)} not among {', '.join(JOINT_FIELDS)}")
        payload = bytearray(_STAMP.size)  # header.stamp: int32 sec, uint32 nanosec
        _string(payload, "")  # header.frame_id
        _align(payload, 4)
        payload.extend(struct.pack("<I", len(names)))
        for name in names:
            _string(payload, name)
        self._offsets = []
        for field in JOINT_FIELDS:
            count = len(names) if field in fields else 0
            _align(payload, 4)
            payload.extend(struct.pack("<I", count))
            if count:
                _align(payload, 8)
                self._offsets.append(len(CDR_LE) + len(payload))
                payload.extend(bytes(8 * count))
        self._doubles = struct.Struct(f"<{len(names)}d")
        self._buffer = bytearray(CDR_LE + payload)

    def pack(self, stamp_ns: int, *arrays: Sequence[float]) -> bytes:
        """The serialized message stamped ``stamp_ns`` (ns since the epoch) with one array of
        values per field, in the order of :data:`JOINT_FIELDS`."""
        buffer = self._buffer
        _STAMP.pack_into(buffer, len(CDR_LE), *divmod(stamp_ns, 1_000_000_000))
        for offset, values in zip(self._offsets, arrays, strict=True):
            self._doubles.pack_into(buffer, offset, *values)
        return bytes(buffer)

    def unpack(self, data: bytes) -> tuple[tuple[float, ...], ...]:
        """The arrays of ``fields`` (in the order of :data:`JOINT_FIELDS`) of a serialized
        message of this layout, as :meth:`pack` writes it (and rclpy, with all three fields):
        the same joint names, which the caller knows (a controller reads its first message
        with rclpy). ValueError if its length is not this layout's or it is not little endian."""
        if len(data) != len(self._buffer) or data[:2] != CDR_LE[:2]:
            raise ValueError(
                f"not a JointState of this layout: {len(data)} bytes ({len(self._buffer)} "
                "expected), encapsulation " + data[:2].hex() + f" ({CDR_LE[:2].hex()} expected)"
            )
        return tuple(self._doubles.unpack_from(data, offset) for offset in self._offsets)


def float64_bytes(value: float) -> bytes:
    """std_msgs/Float64, serialized."""
    return CDR_LE + _DOUBLE.pack(value)


def float64_value(data: bytes) -> float:
    """The value of a serialized std_msgs/Float64, in either byte order (the encapsulation
    header's odd kinds are little endian); NaN if it is too short to hold one."""
    if len(data) < len(CDR_LE) + _DOUBLE.size:
        return math.nan
    return struct.unpack_from("<d" if data[1] & 1 else ">d", data, len(CDR_LE))[0]


def clock_bytes(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock at ``stamp_ns``, serialized."""
    return CDR_LE + _STAMP.pack(*divmod(stamp_ns, 1_000_000_000))


def clock_ns(data: bytes) -> int:
    """The instant (ns) of a serialized rosgraph_msgs/Clock."""
    sec, nanosec = _STAMP.unpack_from(data, len(CDR_LE))
    return sec * 1_000_000_000 + nanosec
