"""The hand-made CDR of pfh_ros/cdr.py read back by rclpy's deserialiser (rmw_fastrtps's
typesupport): a seeded matrix of joint names, stamps and values."""

from __future__ import annotations

import math
import random
import struct

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from pfh_ros.cdr import JOINT_FIELDS, JointStateBytes, float64_bytes, float64_value

CASES = 200


def joint_state(names, stamp_ns, arrays):
    msg = JointState(name=list(names), **{f: list(a) for f, a in arrays.items()})
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    return msg


def random_names(rng):
    alphabet = "abcdefghijklmnopqrstuvwxyz_0123456789"
    return [
        "".join(rng.choice(alphabet) for _ in range(rng.randint(1, 12)))
        for _ in range(rng.randint(1, 5))
    ]


@pytest.mark.parametrize(
    "fields",
    [JOINT_FIELDS, ("position", "velocity"), ("position",), ("velocity", "effort"), ()],
    ids=lambda f: "+".join(f) or "names only",
)
def test_a_joint_state_is_what_rclpy_reads_and_writes(fields):
    rng = random.Random(hash(fields) % 1000)
    for _ in range(CASES):
        names = random_names(rng)
        stamp = rng.randrange(0, 2**31 * 1_000_000_000)
        arrays = {f: [rng.uniform(-1e3, 1e3) for _ in names] for f in fields}
        data = JointStateBytes(names, fields).pack(stamp, *arrays.values())
        expected = joint_state(names, stamp, arrays)
        assert deserialize_message(data, JointState) == expected
        # rclpy's buffer is as long as its size estimate, which aligns the (absent) doubles of
        # an empty sequence to 8, and leaves its padding unset: the bytes differ there only
        theirs = serialize_message(expected)
        assert len(data) == len(theirs) or (len(fields) < 3 and len(data) < len(theirs))


def test_a_joint_state_that_rclpy_serialized_unpacks_to_its_arrays():
    rng = random.Random(11)
    for _ in range(CASES):
        names = random_names(rng)
        arrays = {f: [rng.uniform(-1e3, 1e3) for _ in names] for f in JOINT_FIELDS}
        data = serialize_message(joint_state(names, rng.randrange(0, 2**62), arrays))
        unpacked = JointStateBytes(names).unpack(data)
        assert unpacked == tuple(tuple(a) for a in arrays.values())


def test_a_joint_state_of_another_layout_is_refused_by_unpack():
    theirs = serialize_message(
        joint_state(["psa", "apa"], 1, {f: [1.0, 2.0] for f in JOINT_FIELDS})
    )
    with pytest.raises(ValueError, match="bytes"):
        JointStateBytes(["psa", "apa", "pha"]).unpack(theirs)
    with pytest.raises(ValueError, match="encapsulation 0000"):
        JointStateBytes(["psa", "apa"]).unpack(b"\x00\x00" + theirs[2:])


def test_one_layout_packs_each_sample_anew():
    layout = JointStateBytes(["psa", "apa", "pha"])
    first = layout.pack(1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 9.0))
    second = layout.pack(2, (-1.0, -2.0, -3.0), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
    assert deserialize_message(first, JointState).position.tolist() == [1.0, 2.0, 3.0]
    assert deserialize_message(second, JointState).header.stamp.nanosec == 2


def test_a_float64_is_what_rclpy_reads_and_writes():
    for value in (0.0, -0.0, 42.0, 1e-300, -1.5e300, float("inf")):
        assert deserialize_message(float64_bytes(value), Float64).data == value
        assert float64_bytes(value) == serialize_message(Float64(data=value))


def test_a_float64_reads_back_what_rclpy_serialized_in_either_byte_order():
    rng = random.Random(7)
    values = [0.0, -0.0, 1e-300, -1.5e300, float("inf")]
    values += [rng.uniform(-200.0, 200.0) for _ in range(50)]
    for value in values:
        data = serialize_message(Float64(data=value))
        assert float64_value(data) == value
        big_endian = b"\x00\x00\x00\x00" + struct.pack(">d", value)  # CDR_BE, as OMG CDR
        assert float64_value(big_endian) == value
    assert math.isnan(float64_value(serialize_message(Float64(data=float("nan")))))
    assert math.isnan(float64_value(b"\x00\x01\x00\x00\x00"))  # too short: refused as NaN


def test_an_unknown_field_is_refused():
    with pytest.raises(ValueError, match="current"):
        JointStateBytes(["psa"], ("position", "current"))
