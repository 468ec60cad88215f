"""The hot path's struct codec against rclpy.serialization, both ways."""

import math
import random
import struct

import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header

from hopper_msgs.msg import AppliedTorque, HopperState, LegSensors, PlantInfo, TorqueCommand
from hopper_runtime.wire import FlatCodec, split_ns

FRAMES = ["", "a", "ab", "abc", "hop", "hopp", "hoppe", "hopper", "hopper_", "hopper_leg",
          "base_link_of_the_leg", "bein_\u00fcber"]
TYPES = [LegSensors, HopperState, TorqueCommand, AppliedTorque]


def _value(rng: random.Random, typ: str):
    if typ == "double":
        return rng.choice([rng.uniform(-1e3, 1e3), -0.0, math.inf, -math.inf, 1e-300, math.nan])
    if typ == "uint8":
        return rng.randrange(256)
    if typ == "uint32":
        return rng.randrange(2 ** 32)
    raise AssertionError(typ)


def _same(a, b) -> bool:
    return (math.isnan(a) and math.isnan(b)) if isinstance(a, float) and a != a else a == b


def _sample(msg_type, rng: random.Random, frame: str):
    types = msg_type.get_fields_and_field_types()
    values = [_value(rng, types[f]) for f in list(types)[1:]]
    sec, nanosec = rng.randrange(-2 ** 31, 2 ** 31), rng.randrange(10 ** 9)
    msg = msg_type(header=Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame),
                   **dict(zip(list(types)[1:], values)))
    return (sec, nanosec, frame.encode(), *values), msg


@pytest.mark.parametrize("msg_type", TYPES, ids=lambda t: t.__name__)
def test_bytes_are_the_messages_cdr_both_ways(msg_type):
    codec = FlatCodec(msg_type)
    rng = random.Random(7)
    for frame in FRAMES:
        for _ in range(20):
            expected, msg = _sample(msg_type, rng, frame)
            back = deserialize_message(codec.encode(*expected), msg_type)  # ours -> rclpy
            assert back.header == msg.header
            for f in codec.fields:
                assert _same(getattr(back, f), getattr(msg, f)), (frame, f)
            decoded = codec.decode(serialize_message(msg))  # rclpy -> ours
            assert len(decoded) == len(expected)
            assert all(_same(a, b) for a, b in zip(decoded, expected)), (frame, decoded)


def test_other_encapsulations_go_through_rclpy():
    """Big-endian CDR (encapsulation 00 00) is valid ROS 2 data that the fast path does not
    read: it must still decode, not be read as little-endian."""
    body = struct.pack(">iII6sx5xd", 12, 345, 7, b"hopper", -1.25)
    data = b"\x00\x00\x00\x00" + body
    assert deserialize_message(data, TorqueCommand).torque == -1.25
    assert FlatCodec(TorqueCommand).decode(data) == (12, 345, b"hopper", -1.25)


def test_bad_values_and_types_are_refused():
    with pytest.raises(struct.error):
        FlatCodec(HopperState).encode(0, 0, b"", 256, 0.0, 0.0, 0.0, 0.0, 0)  # phase is uint8
    with pytest.raises(TypeError, match="not a primitive field"):
        FlatCodec(PlantInfo)
    with pytest.raises(TypeError, match="std_msgs/Header"):
        FlatCodec(Time)


def test_split_ns_matches_the_stamp_convention():
    assert split_ns(1_500_000_001) == (1, 500_000_001)
    assert split_ns(999_999_999) == (0, 999_999_999)
