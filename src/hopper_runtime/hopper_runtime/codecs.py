"""Stamps, headers and the hot path's byte codecs of the contract messages (the only place;
the byte layout itself is :mod:`hopper_runtime.wire`)."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from hopper_msgs.msg import AppliedTorque, HopperState, LegSensors, TorqueCommand
from hopper_runtime.wire import FlatCodec, split_ns

FRAME_ID = "hopper"  # every hopper message's header.frame_id
SENSORS = FlatCodec(LegSensors)
STATE = FlatCodec(HopperState)
COMMAND = FlatCodec(TorqueCommand)
APPLIED = FlatCodec(AppliedTorque)


def to_stamp(t: float) -> Time:
    """Seconds -> a stamp, rounded to the nanosecond."""
    return stamp_from_ns(int(round(t * 1e9)))


def stamp_from_ns(ns: int) -> Time:
    """Exact: a stamp made from integer nanoseconds compares equal to them again."""
    sec, nanosec = split_ns(ns)
    return Time(sec=sec, nanosec=nanosec)


def from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def header(t: float) -> Header:
    """The header every message of one sample shares (stamp = sample time)."""
    return Header(stamp=to_stamp(t), frame_id=FRAME_ID)
