"""``ros2 run hopper_sim plant``: the simulated leg behind the contract (timing: plant_core)."""

from __future__ import annotations

import time
from dataclasses import fields

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from hopper_msgs import msg as hm
from hopper_runtime import codecs as rc
from hopper_runtime import node as rn
from hopper_runtime.loop import HotPublisher
from hopper_runtime.wire import split_ns
from hopper_sim import ros_convert
from hopper_sim.node_params import declare_model
from hopper_sim.peers import Peer
from hopper_sim.plant_core import PlantConfig, PlantCore

FRAME = rc.FRAME_ID.encode()
STEP_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class Plant(Node):
    def __init__(self, **options) -> None:
        super().__init__("plant", **options)
        try:
            self.params = declare_model(self)
            cfg = PlantConfig(**{f.name: rn.declare(self, f.name, f.default, f.metadata["doc"],
                                                 *f.metadata["range"])
                                 for f in fields(PlantConfig)})
            lease = rn.declare_lease(self)
            self.core = PlantCore(self.params, cfg, self, time.monotonic)
        except ValueError as exc:  # a model's ParameterError, or a value rn.declare refused
            rn.fail(self, exc)
        self.sample = b""  # the last sample's bytes (sent again as they are)
        self.pub_sensors = HotPublisher(self.create_publisher(hm.LegSensors, "/hopper/sensors",
                                                             rn.STREAM_QOS))
        self.pub_truth = self.create_publisher(hm.HopperState, "/hopper/sim/truth", rn.STREAM_QOS)
        self.pub_joints = self.create_publisher(JointState, "/joint_states", rn.STREAM_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", rn.STREAM_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.pub_info = self.create_publisher(hm.PlantInfo, "/hopper/plant_info", QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        # commands skip the executor (hopper_runtime.loop): in lockstep they pace the plant; in
        # realtime the 1 kHz tick and the command both go through the same loop
        self.cmd_sub = self.create_subscription(hm.TorqueCommand, "/hopper/torque_command",
                                                self.on_command, STEP_QOS, raw=True)
        self.hot_subscriptions = [self.cmd_sub]
        self.progress_sub = None
        if self.core.lockstep:
            # a lockstep plant waits for its peers as long as they live: their liveliness is
            # read on a low-rate topic of each, whose writer offers the lease
            core = self.core
            self.progress_sub = self.create_subscription(
                Time, core.recorder.beacon, self.on_progress, rn.watch_qos(lease),
                event_callbacks=rn.liveliness_events(core.recorder.liveliness))
            for peer, kind in ((core.controller, hm.HopSummary), (core.estimator, hm.PhaseEvent)):
                self.create_subscription(kind, peer.beacon, lambda _m: None,
                                         rn.watch_qos(lease, depth=1), raw=True,
                                         event_callbacks=rn.liveliness_events(peer.liveliness))
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.create_service(SetBool, "~/pause", self.on_pause)
        self.create_timer(1.0, self.report)
        self.pub_info.publish(ros_convert.plant_info(self.get_name(), self.params, cfg))
        if self.core.lockstep:
            self.create_timer(0.002, self.core.lockstep_tick)
        else:
            self.create_timer(self.core.dt, self.core.realtime_tick)

    # -- the core's port ------------------------------------------------------------------------
    def send_sample(self, ns: int, values: tuple[float, ...]) -> tuple[int, int]:
        self.sample = rc.SENSORS.encode(*split_ns(ns), FRAME, *values)  # first, as CDR bytes
        self.pub_sensors.publish(self.sample)
        matched = self.matched()
        # then the rest, only to those who listen (nobody listening: ~30 us a step saved)
        truth, joints, clock = (p.get_subscription_count()
                                for p in (self.pub_truth, self.pub_joints, self.pub_clock))
        if truth or joints or clock:
            sim, hdr = self.core.sim, rc.header(ns * 1e-9)
            if truth:
                self.pub_truth.publish(ros_convert.state_msg(hdr, sim.state, sim.phase, sim.hops))
            if joints:
                self.pub_joints.publish(ros_convert.joint_state_msg(hdr, sim.state, values[4]))
            if clock:
                self.pub_clock.publish(Clock(clock=hdr.stamp))
        return matched

    def send_again(self) -> None:
        self.pub_sensors.publish(self.sample)

    def matched(self) -> tuple[int, int]:
        return self.pub_sensors.get_subscription_count(), self.cmd_sub.get_publisher_count()

    def gone(self, peer: Peer) -> bool:
        return peer.gone(self.count_publishers(peer.stream))

    def ready(self) -> bool:
        return (self.pub_sensors.get_subscription_count() >= self.core.cfg.wait_for_subscribers
                and self.count_publishers("/hopper/torque_command") > 0
                and self.core.recorder_ready())

    def log(self, level: str, text: str) -> None:
        rn.log_at(self.get_logger(), level, text)

    def report(self) -> None:
        warn, message, values = self.core.diagnostics()
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if warn else DiagnosticStatus.OK, name="hopper/plant",
            hardware_id="simulation", message=message,
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        self.pub_diag.publish(DiagnosticArray(header=rc.header(self.core.sim.t), status=[status]))

    # -- callbacks ------------------------------------------------------------------------------
    def on_command(self, data: bytes) -> None:
        sec, nanosec, _frame, torque = rc.COMMAND.decode(data)  # raw: TorqueCommand's CDR
        self.core.on_command(sec * 1_000_000_000 + nanosec, torque)

    def on_progress(self, msg: Time) -> None:
        self.core.recorder_progress(rc.stamp_ns(msg) * 1e-9)

    def on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.core.reset()
        res.success, res.message = True, f"dropped again from {self.core.cfg.drop_height} m"
        return res

    def on_pause(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        self.core.pause(bool(req.data))
        res.success = True
        res.message = f"{'paused' if req.data else 'running'} at t = {self.core.sim.t:.9f} s"
        return res

    def on_exit(self) -> None:
        """Report once more, and give a recorder that is behind up to ``ON_EXIT_LIMIT`` (2 s)
        to catch up before the writers go, which drops what it has not received (not one that
        has left already: ``./hopper run`` stops the recorder first)."""
        self.report()
        if self.progress_sub is not None and self.progress_sub.get_publisher_count():
            take = rn.take_one(self.progress_sub)
            self.core.let_recorder_catch_up(lambda: rc.stamp_ns(m) * 1e-9 if (m := take())
                                            is not None else None, time.sleep,
                                            rn.ON_EXIT_LIMIT)


def main(args: list[str] | None = None) -> None:
    rn.spin(Plant, args)
