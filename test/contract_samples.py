"""One sample value of every hopper_msgs type (shared by the contract tests)."""

import math

from hopper_msgs.msg import (
    AppliedTorque,
    HopperState,
    HopSummary,
    LegSensors,
    PhaseEvent,
    PlantInfo,
    TorqueCommand,
)

SAMPLES = {
    LegSensors: dict(body_height=0.61, actuator_length=0.012, motor_velocity=-35.5,
                     leg_length=math.nan, motor_torque=1.1, commanded_torque=1.3),
    TorqueCommand: dict(torque=-0.75),
    AppliedTorque: dict(torque=0.42),
    HopperState: dict(phase=HopperState.STANCE, body_height=0.59, body_velocity=-1.2,
                      actuator_length=0.02, actuator_velocity=0.1, hop=7),
    PhaseEvent: dict(event=PhaseEvent.APEX, hop=3, body_height=0.7, body_velocity=0.0,
                     actuator_velocity=-0.01),
    HopSummary: dict(hop=4, apex_height=0.71, touchdown_velocity=-1.5, liftoff_velocity=1.5,
                     stance_duration=0.16, flight_duration=0.3, motor_energy=11.7,
                     mean_stance_power=73.0, peak_power=88.0, peak_torque=1.25),
    PlantInfo: dict(plant=PlantInfo.SIMULATION, node_name="plant", control_rate=1000.0,
                    timing_mode="lockstep", parameter_names=["m_b", "k"],
                    parameter_values=[9.5, 4000.0]),
}


def build(t):
    msg = t(**SAMPLES[t])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345_000_000
    return msg
