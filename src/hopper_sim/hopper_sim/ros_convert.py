"""The plant's messages built from the model's values (its ground truth and joint state)."""

from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from hopper_msgs.msg import HopperState, PlantInfo
from hopper_runtime.codecs import header
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams
from hopper_sim.plant_core import PlantConfig


def state_msg(hdr: Header, x: State, phase: Phase, hops: int) -> HopperState:
    return HopperState(header=hdr, phase=int(phase), body_height=x.z, body_velocity=x.zdot,
                       actuator_length=x.p, actuator_velocity=x.pdot, hop=hops)


def joint_state_msg(hdr: Header, x: State, force: float) -> JointState:
    return JointState(header=hdr, name=["body_height", "actuator"], position=[x.z, x.p],
                      velocity=[x.zdot, x.pdot], effort=[0.0, force])


def plant_info(name: str, params: HopperParams, cfg: PlantConfig) -> PlantInfo:
    """What the simulated plant is: the robot's parameters and its timing."""
    d = params.as_dict()
    return PlantInfo(header=header(0.0), plant=PlantInfo.SIMULATION, node_name=name,
                     control_rate=cfg.control_rate, timing_mode=cfg.timing_mode,
                     parameter_names=list(d), parameter_values=list(d.values()))
