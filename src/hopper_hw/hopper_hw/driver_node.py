"""``ros2 run hopper_hw driver --ros-args -p port:=/dev/ttyACM0``: the real leg on the
simulator's contract, with services ~/arm, ~/disarm, ~/estop (std_srvs/Trigger). The logic
and its safety rules are in :mod:`hopper_hw.driver_core`."""

from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from hopper_hw import odrive_ascii as oa
from hopper_hw.driver_core import command_writers
from hopper_hw.driver_ros import declare_driver, driver_report, joint_state, plant_info
from hopper_hw.motor import LinkError
from hopper_msgs.msg import AppliedTorque, LegSensors, PlantInfo, TorqueCommand
from hopper_runtime import codecs as rc
from hopper_runtime.node import (
    RECORDER_READY,
    RECORDER_READY_QOS,
    STREAM_QOS,
    fail,
    log_at,
    spin,
)
from hopper_runtime.wire import split_ns
from hopper_sim.command_gate import CommandGate
from hopper_sim.params import ParameterError

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
COMMAND_TOPIC = "/hopper/torque_command"
FRAME = rc.FRAME_ID.encode()


class Driver(Node):
    def __init__(self) -> None:
        super().__init__("driver")
        try:
            setup = declare_driver(self)
        except (ParameterError, ValueError) as exc:
            fail(self, exc)
        self.params, self.port, self.core = setup.params, setup.port, setup.core
        self.controller_node = setup.controller_node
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
            self.pub_joints.publish(joint_state(stamp_ns, s))
        self.tick_times.append(now)

    def check_writers(self) -> None:
        """The command topic's publishers, from the ROS graph, to the core: armed only while
        the configured controller is the only one. (The message info of rclpy here does not
        name a message's writer, so a command cannot be told apart by who sent it: while
        another publisher is in the graph, every command is refused.)"""
        infos = self.get_publishers_info_by_topic(COMMAND_TOPIC)
        self.n_writers = len(infos)
        verdict = command_writers([(i.node_namespace, i.node_name) for i in infos],
                                  self.controller_node, COMMAND_TOPIC)
        self.check_recorder()
        was = self.core.state_name()
        self.core.writers(*verdict)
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
        return self.answered(res, "disarmed")

    def on_estop(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.core.estop()
        return self.answered(res, "e-stop: disarmed, latched until ~/arm")

    def answered(self, res: Trigger.Response, message: str) -> Trigger.Response:
        self.flush_notices("")
        res.success, res.message = True, message
        return res

    def on_exit(self) -> None:
        self.core.disarm()  # the motor without torque before the process goes
        self.core.device.close()

    def publish_info(self) -> None:
        self.pub_info.publish(plant_info(self.params, self.core.config, self.get_name()))

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        self.tick_times = [t for t in self.tick_times if now - t <= 1.0]
        self.pub_diag.publish(driver_report(self.core.report(now), self.port,
                                            len(self.tick_times), self.gate.stats()))


def main(args: list[str] | None = None) -> None:
    spin(Driver, args)
