"""The plant's messages built from the model's values (its ground truth and joint state)."""

from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from hopper_msgs.msg import HopperState
from hopper_sim.model import Phase, State


def state_msg(hdr: Header, x: State, phase: Phase, hops: int) -> HopperState:
    return HopperState(header=hdr, phase=int(phase), body_height=x.z, body_velocity=x.zdot,
                       actuator_length=x.p, actuator_velocity=x.pdot, hop=hops)


def joint_state_msg(hdr: Header, x: State, force: float) -> JointState:
    return JointState(header=hdr, name=["body_height", "actuator"], position=[x.z, x.p],
                      velocity=[x.zdot, x.pdot], effort=[0.0, force])
