"""Conversions between the core's values and hopper_msgs / standard messages (the only place;
the lockstep hot path's byte form of the same messages is in :mod:`hopper_sim.wire`)."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from hopper_msgs.msg import HopperState, LegSensors, TorqueCommand
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from hopper_sim.model import Phase, State
from hopper_sim.wire import FlatCodec, split_ns

FRAME_ID = "hopper"  # every hopper message's header.frame_id
SENSORS = FlatCodec(LegSensors)  # the hot path's byte forms (hopper_sim.wire)
STATE = FlatCodec(HopperState)
COMMAND = FlatCodec(TorqueCommand)


def to_stamp(t: float) -> Time:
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


def state_msg(hdr: Header, x: State, phase: Phase, hops: int) -> HopperState:
    return HopperState(header=hdr, phase=int(phase), body_height=x.z, body_velocity=x.zdot,
                       actuator_length=x.p, actuator_velocity=x.pdot, hop=hops)


def joint_state_msg(hdr: Header, x: State, force: float) -> JointState:
    return JointState(header=hdr, name=["body_height", "actuator"], position=[x.z, x.p],
                      velocity=[x.zdot, x.pdot], effort=[0.0, force])
