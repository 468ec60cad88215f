"""``ros2 run hopper_hw driver --ros-args -p port:=/dev/ttyACM0``: the real leg on the
simulator's contract, with services ~/arm, ~/disarm, ~/estop (std_srvs/Trigger). The logic
and its safety rules are in :mod:`hopper_hw.driver_core`."""

from __future__ import annotations

import math
import time
from dataclasses import fields

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from hopper_hw import odrive_ascii as oa
from hopper_hw.driver_core import DriverConfig, LegDriver
from hopper_hw.motor import LinkError, open_controller
from hopper_msgs.msg import AppliedTorque, LegSensors, PlantInfo, TorqueCommand
from hopper_runtime import codecs as rc
from hopper_runtime.node import (
    RECORDER_READY,
    RECORDER_READY_QOS,
    STREAM_QOS,
    declare,
    fail,
    log_at,
    spin,
)
from hopper_runtime.wire import split_ns
from hopper_sim.command_gate import CommandGate
from hopper_sim.node_params import declare_model
from hopper_sim.params import ParameterError

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
COMMAND_TOPIC = "/hopper/torque_command"
FRAME = rc.FRAME_ID.encode()


class Driver(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        try:
            self.params = declare_model(self)
            self.port = declare(self, "port", "/dev/ttyACM0", "serial port of the controller")
            kind = declare(self, "motor_controller", "odrive", "odrive (ASCII protocol)")
            baud = declare(self, "baudrate", 115200, "serial baud rate (USB CDC ignores it)")
            reply_timeout = declare(self, "reply_timeout", 0.01, "wait for a reply [s]")
            can_interface = declare(self, "can_interface", "",
                                    "CANSimple on this python-can interface (socketcan, "
                                    "udp_multicast); empty: ASCII on port")
            can_channel = declare(self, "can_channel", "", "CAN channel (can0; udp_multicast:"
                                  " a multicast group, default 239.74.163.2)")
            node_id = declare(self, "node_id", 0, "CAN node id of the motor axis (the body "
                              "encoder is node_id + 1)")
            endpoints = declare(self, "endpoints", "", "CAN: the board's flat_endpoints.json")
            self.controller_node = declare(
                self, "controller_node", "/controller", "the only node allowed to publish "
                "/hopper/torque_command: armed only while it is the sole publisher")
            d = DriverConfig(torque_limit=self.params.tau_hat)
            values = {f.name: declare(self, f.name, getattr(d, f.name), f"driver: {f.name}")
                      for f in fields(DriverConfig)}
            device = open_controller(kind, self.port, baud, reply_timeout, can_interface,
                                     can_channel, node_id, endpoints)
            if can_interface:
                self.port = f"can:{can_interface}:{can_channel or 'default'}:{node_id}"
            self.core = LegDriver(device, self.params, DriverConfig(**values))
        except (ParameterError, ValueError) as exc:
            fail(self, exc)
        self.gate = CommandGate(self.params.tau_hat, 1.0 / self.core.config.control_rate)
        self.tick_times: list[float] = []  # monotonic times of the last second's samples
        self.pub_sensors = self.create_publisher(LegSensors, "/hopper/sensors", STREAM_QOS)
        self.pub_joints = self.create_publisher(JointState, "/joint_states", STREAM_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.pub_applied = self.create_publisher(AppliedTorque, "/hopper/applied_torque",
                                                 STREAM_QOS)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_info = self.create_publisher(PlantInfo, "/hopper/plant_info", latched)
        # the 1 kHz messages go as CDR bytes (hopper_runtime.wire), as the simulator's do
        self.hot_subscriptions = [self.create_subscription(
            TorqueCommand, COMMAND_TOPIC, self.on_command, QOS, raw=True)]
        for name in ("arm", "disarm", "estop"):
            self.create_service(Trigger, f"~/{name}", getattr(self, f"on_{name}"))
        self.last_tick = 0.0
        if self.core.device.sends_cycles:
            # a board that sends its estimates by itself (CAN): one sample per estimate, ticked
            # from the bus's receive thread through a guard condition; the timer only keeps the
            # connection and the housekeeping going while no estimate comes
            wake = self.create_guard_condition(self.tick)
            self.core.device.on_estimate = wake.trigger
            self.create_timer(0.01, self.tick_if_quiet)
        else:
            self.create_timer(1.0 / self.core.config.control_rate, self.tick)
        self.create_timer(1.0, self.publish_diagnostics)
        if self.core.config.wait_for_recorder:  # arm_on_start once the recorder reads all
            self.create_subscription(Time, RECORDER_READY, self.on_recorder_ready,
                                     RECORDER_READY_QOS)
        self.recorder_said = False
        self.n_writers = -1
        self.create_timer(0.1, self.check_writers)  # and at every command whose count changed
        self.publish_info()

    def tick_if_quiet(self) -> None:
        if time.monotonic() - self.last_tick > 0.01:
            self.tick()

    def tick(self) -> None:
        """One sample, and on a board that sends its cycles by itself (CAN) every further cycle
        already received: after a late tick each cycle still gets its sample and command."""
        self.tick_once()
        for _ in range(self.core.device.pending()):  # the backlog now, not what comes on
            if not self.core.connected:
                return
            self.tick_once()

    def tick_once(self) -> None:
        """Read the encoders, publish the sample (stamped with the system clock at the middle
        of the read exchange, or the transport's receive time where it gives one)."""
        now = self.last_tick = time.monotonic()
        was = self.core.state_name()
        s = self.core.tick(now)
        self.flush_notices(was)
        if s is None:
            return
        stamp_ns = self.core.read_ns
        sec, nanosec = split_ns(stamp_ns)
        self.pub_sensors.publish(rc.SENSORS.encode(sec, nanosec, FRAME, s.z, s.p, s.omega,
                                                   math.nan, s.applied, s.commanded))
        self.gate.sample_sent(stamp_ns, now)
        if self.pub_joints.get_subscription_count():  # only for those who listen
            self.pub_joints.publish(JointState(
                header=Header(stamp=rc.stamp_from_ns(stamp_ns), frame_id=rc.FRAME_ID),
                name=["body_height", "actuator"], position=[s.z, s.p],
                velocity=[s.zdot, s.pdot], effort=[0.0, s.applied]))
        self.tick_times.append(now)

    def check_writers(self) -> None:
        """The command topic's publishers, from the ROS graph, to the core: armed only while
        the configured controller is the only one. (The message info of rclpy here does not
        name a message's writer, so a command cannot be told apart by who sent it: while
        another publisher is in the graph, every command is refused.)"""
        infos = self.get_publishers_info_by_topic(COMMAND_TOPIC)
        self.n_writers = len(infos)
        # a writer discovered before its node's name has arrived is named _NODE_NAME_UNKNOWN_
        # for a moment (seen as the controller started): not yet known, neither the
        # controller nor another node; while one is there, no command is taken
        pending = [i for i in infos if i.node_name == "_NODE_NAME_UNKNOWN_"]
        names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                       if i.node_name != "_NODE_NAME_UNKNOWN_")
        mine = [n for n in names if n == self.controller_node]
        foreign = [n for n in names if n != self.controller_node]
        if pending and not foreign:
            why = f"a publisher of {COMMAND_TOPIC} not identified yet"
        elif foreign:
            why = f"{', '.join(foreign)} publishes {COMMAND_TOPIC}"
        elif not mine:
            why = f"no publisher of {COMMAND_TOPIC} (the controller {self.controller_node})"
        elif len(mine) > 1:
            why = f"{len(mine)} publishers named {self.controller_node} on {COMMAND_TOPIC}"
        else:
            why = f"{self.controller_node} is the only publisher of {COMMAND_TOPIC}"
        self.check_recorder()
        was = self.core.state_name()
        self.core.writers(not pending and len(names) == 1 and len(mine) == 1,
                          bool(foreign) or len(mine) > 1, why, bool(pending))
        self.flush_notices(was)

    def on_command(self, data: bytes) -> None:
        """Command (TorqueCommand's CDR bytes) -> guard -> motor (or refused and counted)."""
        if self.count_publishers(COMMAND_TOPIC) != self.n_writers:  # 5 us: at every command
            self.check_writers()
        sec, nanosec, _frame, torque = rc.COMMAND.decode(data)
        stamp = sec * 1_000_000_000 + nanosec
        now = time.monotonic()
        self.gate.command_received(stamp, now)
        was = self.core.state_name()
        self.core.command(torque, (time.time_ns() - stamp) * 1e-9, now)
        self.flush_notices(was)

    def on_recorder_ready(self, _msg: Time) -> None:
        self.recorder_said = True
        self.check_recorder()

    def check_recorder(self) -> None:
        """Ready once the recorder said so and this node's writers of the samples and of the
        torque writes know a reader too (matching goes both ways, each on its own: the first
        writes would otherwise go out before the bag listens)."""
        if self.recorder_said and not self.core.recorder_ready and all(
                p.get_subscription_count() for p in (self.pub_sensors, self.pub_applied)):
            self.core.recorder_ready = True
            self.get_logger().info("the recorder reads every stream of the chain and the "
                                   "torque writes: arm_on_start may arm")

    def flush_notices(self, state_before: str) -> None:
        self.core.settle_writes()
        for ns, tau in self.core.sent:
            self.pub_applied.publish(rc.APPLIED.encode(*split_ns(ns), FRAME, tau))
        self.core.sent.clear()
        for level, text in self.core.notices:
            log_at(self.get_logger(), level, text)
        self.core.notices.clear()
        if self.core.state_name() != state_before:
            self.publish_diagnostics()  # state changes are reported at once

    def on_arm(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        try:
            res.message, res.success = self.core.arm("service", time.monotonic()), True
        except (LinkError, oa.ProtocolError) as exc:
            res.message, res.success = f"not armed: {exc}", False
        self.flush_notices("")
        return res

    def on_disarm(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.core.disarm()
        self.flush_notices("")
        res.success, res.message = True, "disarmed"
        return res

    def on_estop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.core.estop()
        self.flush_notices("")
        res.success, res.message = True, "e-stop: disarmed, latched until ~/arm"
        return res

    def on_exit(self) -> None:
        self.core.disarm()  # the motor without torque before the process goes
        self.core.device.close()

    def publish_info(self) -> None:
        c = self.core.config
        d = {**self.params.as_dict(), **{f.name: float(getattr(c, f.name))
                                         for f in fields(DriverConfig)}}
        self.pub_info.publish(PlantInfo(
            header=rc.header(time.time()), plant=PlantInfo.HARDWARE, node_name=self.get_name(),
            control_rate=c.control_rate, timing_mode="realtime", parameter_names=list(d),
            parameter_values=list(d.values())))

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        self.tick_times = [t for t in self.tick_times if now - t <= 1.0]
        values = {**self.core.report(now), "port": self.port,
                  "control_rate_hz": str(len(self.tick_times)),
                  **{k: v for k, v in self.gate.stats().items()
                     if k.startswith(("latency", "commands"))}}
        state = values["state"]
        level = {"armed": DiagnosticStatus.OK, "disarmed": DiagnosticStatus.WARN}.get(
            state, DiagnosticStatus.ERROR)
        status = DiagnosticStatus(
            level=level, name="hopper/driver", hardware_id=self.port,
            message=f"{state}, {values['control_rate_hz']} Hz, device errors: "
                    f"{values['device_errors']}",
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        self.pub_diag.publish(DiagnosticArray(header=rc.header(time.time()), status=[status]))


def main(args: list[str] | None = None) -> None:
    spin(Driver, args)
