"""The hardware driver node's ROS edge beside :mod:`hopper_hw.driver_node`: its parameters,
declared with their descriptors, and the core built from them; its reports as messages."""

from __future__ import annotations

import time
from dataclasses import dataclass, fields

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from hopper_hw.driver_core import DriverConfig, LegDriver, Sample
from hopper_hw.motor import open_controller
from hopper_msgs.msg import PlantInfo
from hopper_runtime import codecs as rc
from hopper_runtime.node import declare
from hopper_sim.node_params import declare_model
from hopper_sim.params import HopperParams


@dataclass
class DriverSetup:
    params: HopperParams  # the robot's model
    port: str  # the board's link as reported: the serial port, or can:INTERFACE:CHANNEL:ID
    controller_node: str  # the only node allowed to publish the torque commands
    core: LegDriver  # the driver's logic on the opened board


def declare_driver(node) -> DriverSetup:
    """Declare the driver's parameters on ``node``, open the board they name and build the
    core. Raises ParameterError or ValueError naming a bad parameter and its allowed values."""
    params = declare_model(node)
    port = declare(node, "port", "/dev/ttyACM0", "serial port of the controller")
    kind = declare(node, "motor_controller", "odrive", "odrive (ASCII protocol)")
    baud = declare(node, "baudrate", 115200, "serial baud rate (USB CDC ignores it)")
    reply_timeout = declare(node, "reply_timeout", 0.01, "wait for a reply [s]")
    can_interface = declare(node, "can_interface", "", "CANSimple on this python-can "
                            "interface (socketcan, udp_multicast); empty: ASCII on port")
    can_channel = declare(node, "can_channel", "", "CAN channel (can0; udp_multicast: a "
                          "multicast group, default 239.74.163.2)")
    node_id = declare(node, "node_id", 0, "CAN node id of the motor axis (the body encoder "
                      "is node_id + 1)")
    endpoints = declare(node, "endpoints", "", "CAN: the board's flat_endpoints.json")
    controller_node = declare(node, "controller_node", "/controller", "the only node allowed "
                              "to publish /hopper/torque_command: armed only while it is the "
                              "sole publisher")
    d = DriverConfig(torque_limit=params.tau_hat)
    values = {f.name: declare(node, f.name, getattr(d, f.name), f"driver: {f.name}")
              for f in fields(DriverConfig)}
    device = open_controller(kind, port, baud, reply_timeout, can_interface, can_channel,
                             node_id, endpoints)
    if can_interface:
        port = f"can:{can_interface}:{can_channel or 'default'}:{node_id}"
    return DriverSetup(params, port, controller_node,
                       LegDriver(device, params, DriverConfig(**values)))


def plant_info(params: HopperParams, config: DriverConfig, node_name: str) -> PlantInfo:
    """The latched description of this plant: the hardware, the model and the driver's
    configuration, as the simulator's plant gives its own."""
    d = {**params.as_dict(), **{f.name: float(getattr(config, f.name))
                                for f in fields(DriverConfig)}}
    return PlantInfo(header=rc.header(time.time()), plant=PlantInfo.HARDWARE,
                     node_name=node_name, control_rate=config.control_rate,
                     timing_mode="realtime", parameter_names=list(d),
                     parameter_values=list(d.values()))


def driver_report(report: dict[str, str], port: str, rate: int,
                  gate: dict[str, str]) -> DiagnosticArray:
    """The driver's report on /diagnostics: the core's ``report``, the ``rate`` of samples
    over the last second and the command gate's latencies and counts; OK while armed, WARN
    disarmed, ERROR otherwise (an e-stop, a lost link, a device error)."""
    values = {**report, "port": port, "control_rate_hz": str(rate),
              **{k: v for k, v in gate.items() if k.startswith(("latency", "commands"))}}
    state = values["state"]
    level = {"armed": DiagnosticStatus.OK, "disarmed": DiagnosticStatus.WARN}.get(
        state, DiagnosticStatus.ERROR)
    status = DiagnosticStatus(
        level=level, name="hopper/driver", hardware_id=port,
        message=f"{state}, {values['control_rate_hz']} Hz, device errors: "
                f"{values['device_errors']}",
        values=[KeyValue(key=k, value=v) for k, v in values.items()])
    return DiagnosticArray(header=rc.header(time.time()), status=[status])


def joint_state(stamp_ns: int, s: Sample) -> JointState:
    """A sample as /joint_states (for RViz and the like): the body height and the actuator."""
    return JointState(header=Header(stamp=rc.stamp_from_ns(stamp_ns), frame_id=rc.FRAME_ID),
                      name=["body_height", "actuator"], position=[s.z, s.p],
                      velocity=[s.zdot, s.pdot], effort=[0.0, s.applied])
