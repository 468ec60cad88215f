"""``ros2 run hopper_sim plant``: the simulated leg behind the hopper_msgs contract."""

from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from hopper_msgs.msg import (
    HopperState,
    HopSummary,
    LegSensors,
    PhaseEvent,
    PlantInfo,
    TorqueCommand,
)
from hopper_runtime import codecs as rc
from hopper_runtime.loop import HotPublisher
from hopper_runtime.node import STREAM_QOS, declare, declare_lease, fail, spin, watch_qos
from hopper_runtime.wire import split_ns
from hopper_sim import ros_convert
from hopper_sim.command_gate import CommandGate
from hopper_sim.hybrid import HybridSimulator
from hopper_sim.model import ModelError, State
from hopper_sim.node_params import declare_model
from hopper_sim.params import ParameterError
from hopper_sim.peers import Peer
from hopper_sim.recorder_pace import RecorderPace
from hopper_sim.sensors import SensorModel, SensorSampler

FRAME = rc.FRAME_ID.encode()

STEP_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LOOK_AFTER = 0.01  # s of wall time waiting for a command before the plant looks at its peers


class Plant(Node):
    def __init__(self, **options) -> None:
        super().__init__("plant", **options)
        try:
            self.params = declare_model(self)
            self.rate = declare(self, "control_rate", 1000.0, "sensor rate [Hz]", 10.0, 10000.0)
            self.mode = declare(self, "timing_mode", "lockstep", "lockstep | realtime")
            self.drop = declare(self, "drop_height", 0.70, "drop from rest at z [m] (>= l0)",
                                0.0, 5.0)
            self.timeout = declare(self, "command_timeout", 0.02, "stale command [s]", 0.0, 10.0)
            self.pace = declare(self, "degraded_pace", 1.0, "lockstep without commands: "
                                "zero-torque sim seconds per wall second", 0.01, 10.0)
            self.listeners = declare(self, "wait_for_subscribers", 1,
                                     "lockstep starts once this many nodes read /hopper/sensors "
                                     "(2 with a recorder)")
            self.run_until = declare(self, "run_until", 0.0, "stop stepping at this sim time "
                                     "and report it on /diagnostics [s] (0: run on)", 0.0, 1e9)
            lag = declare(self, "record_max_lag", 0.25, "lockstep: hold while the recorder is "
                          "this far behind [sim s]", 0.01, 10.0)
            lease = declare_lease(self)
            noise = declare(self, "sensor_noise", True, "encoder quantisation and pot noise")
            seed = declare(self, "seed", 1, "sensor noise seed")
            if self.mode not in ("lockstep", "realtime"):
                raise ParameterError(f"timing_mode = {self.mode!r}: allowed: lockstep, realtime")
            if self.drop < self.params.l0:
                raise ParameterError(f"drop_height = {self.drop}: allowed range is "
                                     f"[l0 = {self.params.l0}, 5.0] m")
        except ParameterError as exc:
            fail(self, exc)
        self.dt = 1.0 / self.rate
        self.sim = HybridSimulator(self.params)
        self.sensors = SensorSampler(self.params, SensorModel(enabled=noise, seed=seed), self.dt)
        self.gate = CommandGate(self.params.tau_hat, self.dt)
        self.brake = RecorderPace(lag)
        self.counts = self.gate.counts
        self.rt_origin: float | None = None
        self.paused = False
        self.finished = False  # run_until reached: the plant holds still
        self.pub_sensors = HotPublisher(self.create_publisher(LegSensors, "/hopper/sensors",
                                                             STREAM_QOS))
        self.pub_truth = self.create_publisher(HopperState, "/hopper/sim/truth", STREAM_QOS)
        self.pub_joints = self.create_publisher(JointState, "/joint_states", STREAM_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", STREAM_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.pub_info = self.create_publisher(PlantInfo, "/hopper/plant_info", latched)
        cmd_sub = self.create_subscription(TorqueCommand, "/hopper/torque_command",
                                           self.on_command, STEP_QOS, raw=True)
        # commands skip the executor (hopper_runtime.loop): in lockstep they pace the plant; in
        # realtime the 1 kHz tick and the command both go through the same loop, which cut the
        # share of commands later than one period from 29 % to 5 % here (bench_graph.py)
        self.hot_subscriptions = [cmd_sub]
        self.cmd_sub = cmd_sub
        self.progress_sub = None
        # lockstep waits for its peers as long as they live (hopper_sim.peers): liveliness is
        # read on a low-rate topic of each (whose writer offers the lease), and a recorder's
        # progress brakes the plant
        self.controller = Peer("controller", "/hopper/torque_command", "/hopper/hop_summary")
        self.estimator = Peer("estimator", "/hopper/state", "/hopper/events")
        self.recorder = Peer("recorder", "/hopper/recorder/progress",
                             "/hopper/recorder/progress")
        if self.mode == "lockstep":
            self.progress_sub = self.create_subscription(
                Time, self.recorder.beacon, self.on_progress, watch_qos(lease),
                event_callbacks=self.liveliness(self.recorder))
            for peer, kind in ((self.controller, HopSummary), (self.estimator, PhaseEvent)):
                self.create_subscription(kind, peer.beacon, lambda _m: None,
                                         watch_qos(lease, depth=1), raw=True,
                                         event_callbacks=self.liveliness(peer))
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.create_service(SetBool, "~/pause", self.on_pause)
        self.create_timer(1.0, self.publish_diagnostics)
        self.reset()
        self.publish_info()
        if self.mode == "lockstep":
            self.create_timer(0.002, self.lockstep_watchdog)
        else:
            self.create_timer(self.dt, self.realtime_tick)

    def reset(self) -> None:
        self.sim.reset(State(self.drop, 0.0, self.params.p_min, 0.0))
        self.sim.set_input(0.0)
        self.sensors.reset()
        self.cmd, self.cmd_t = 0.0, -math.inf
        self.pending: float | None = None  # lockstep: the answer that came while paused
        # the last sample's bytes, its readers and the command writers matched when it went out
        self.sample, self.readers, self.writers = b"", 0, 0
        self.started = False
        self.degraded = False
        self.finished = False
        self.rt_origin = None
        self.brake.cancel()
        self.waiting_since = time.monotonic()

    def publish_info(self) -> None:
        d = self.params.as_dict()
        self.pub_info.publish(PlantInfo(
            header=rc.header(0.0), plant=PlantInfo.SIMULATION, node_name=self.get_name(),
            control_rate=self.rate, timing_mode=self.mode, parameter_names=list(d),
            parameter_values=list(d.values())))

    def publish_sample(self) -> None:
        """Publish the sample for the current sim time (and /clock)."""
        t, x = self.sim.t, self.sim.state
        z, p, omega, leg = self.sensors.sample(x, self.sim.phase)
        ns = int(round(t * 1e9))
        sec, nanosec = split_ns(ns)
        applied = self.sim.applied_torque()
        # the sensor sample first, as CDR bytes (hopper_runtime.wire): the estimator works on it
        # while the plant publishes the rest
        self.sample = rc.SENSORS.encode(sec, nanosec, FRAME, z, p, omega, leg, applied,
                                        float(self.sim.y[5]))
        self.pub_sensors.publish(self.sample)
        self.readers = self.pub_sensors.get_subscription_count()
        self.writers = self.cmd_sub.get_publisher_count()
        self.waiting_since = time.monotonic()
        self.gate.sample_sent(ns, self.waiting_since)
        # the rest only to those who listen (a late subscriber is matched, then served): with
        # nobody on them they cost the plant about 30 us a step of building and publishing
        truth, joints, clock = (pub.get_subscription_count()
                                for pub in (self.pub_truth, self.pub_joints, self.pub_clock))
        if not (truth or joints or clock):
            return
        hdr = rc.header(t)
        if truth:
            self.pub_truth.publish(ros_convert.state_msg(hdr, x, self.sim.phase, self.sim.hops))
        if joints:
            self.pub_joints.publish(ros_convert.joint_state_msg(hdr, x, applied))
        if clock:
            self.pub_clock.publish(Clock(clock=hdr.stamp))

    def step(self, torque: float) -> None:
        try:
            self.sim.set_input(torque)
            self.sim.advance(self.dt)
        except ModelError as exc:
            self.get_logger().error(f"model failure, resetting: {exc}")
            self.reset()
        self.counts["steps"] += 1

    def on_command(self, data: bytes) -> None:
        """Lockstep: a command for the current sample advances the plant; realtime: hold it.
        (The subscription is raw: ``data`` is the TorqueCommand's CDR, see hopper_runtime.wire.)"""
        sec, nanosec, _frame, torque = rc.COMMAND.decode(data)
        ok = self.gate.valid(torque)
        stamp = sec * 1_000_000_000 + nanosec
        self.gate.command_received(stamp, time.monotonic())
        now = int(round(self.sim.t * 1e9))
        if self.mode == "realtime":
            if stamp > now or now - stamp > self.timeout * 1e9:
                self.counts["stale_stamp"] += 1
            elif ok:  # fresh for command_timeout after the sample it answers
                self.cmd, self.cmd_t = torque, stamp * 1e-9
            return
        if self.degraded and ok and 0 <= now - stamp <= 0.05e9:
            # a controller answers again: back to strict lockstep from the current sample
            self.degraded = False
            self.get_logger().info("torque commands are back: lockstep resumes")
        if stamp != now:
            self.counts["stale_stamp"] += 1
            return
        if self.degraded or self.finished:
            return
        if self.paused:  # the answer is kept: it advances the plant once unpaused
            self.pending = torque if ok else 0.0
            return
        self.answer(torque if ok else 0.0)

    def answer(self, torque: float) -> None:
        """Lockstep: the command for the current sample arrived; step and publish the next."""
        self.step(torque)
        if not self.reached_end() and not self.brake.hold(self.sim.t):
            self.publish_sample()

    def on_progress(self, msg: Time) -> None:
        """The recorder wrote up to this sample: a held sample may go out."""
        self.brake.progress(rc.stamp_ns(msg) * 1e-9)
        self.release_held()

    def on_exit(self) -> None:
        """Stopping: report the counters once more, and give a recorder that is behind up to
        2 s to catch up (to within its report interval of 20 samples) before the writers go,
        which drops what it has not received."""
        self.publish_diagnostics()
        sub = self.progress_sub
        end = time.monotonic() + 2.0
        while (sub is not None and self.brake.recorded is not None and time.monotonic() < end
               and self.brake.recorded < self.sim.t - 25 * self.dt):
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                time.sleep(0.005)
            else:
                self.brake.progress(rc.stamp_ns(taken[0]) * 1e-9)

    @staticmethod
    def liveliness(peer: Peer) -> SubscriptionEventCallbacks:
        return SubscriptionEventCallbacks(liveliness=lambda info: peer.liveliness(
            info.alive_count))

    def gone(self, peer: Peer) -> bool:
        return peer.gone(self.count_publishers(peer.stream))

    def release_held(self) -> None:
        """A held sample goes out once the recorder caught up or is gone."""
        if self.brake.holding and self.brake.release(self.sim.t, not self.gone(self.recorder)):
            self.publish_sample()

    def reached_end(self) -> bool:
        """At run_until: stop stepping, say so on /diagnostics at once."""
        if self.run_until > 0.0 and self.sim.t >= self.run_until - 0.5 * self.dt:
            if not self.finished:
                self.finished = True
                self.get_logger().info(f"run_until = {self.run_until} s reached: holding")
                self.publish_diagnostics()
            return True
        return False

    def lockstep_watchdog(self) -> None:
        """Start once someone listens and answers; then wait for each command for as long as the
        controller and the estimator live, and run on with zero torque once one is gone."""
        if self.paused or self.finished:
            return
        if self.brake.holding:  # waiting for the recorder, not for a command
            self.release_held()
            return
        if not self.started:
            if self.graph_ready():
                self.started = True
                self.publish_sample()
            return
        now = time.monotonic()
        if self.degraded:
            # nobody answers: run on with zero torque at about real time, so the hopper settles
            # passively instead of crawling at one step per check
            n = min(int((now - self.waiting_since) * self.pace / self.dt), 20)
            for _ in range(n):
                self.step(0.0)
                if self.reached_end():
                    return
                self.publish_sample()
            return
        if now - self.waiting_since < LOOK_AFTER:  # the answer is usually on its way
            return
        readers = self.pub_sensors.get_subscription_count()
        writers = self.cmd_sub.get_publisher_count()
        if readers > self.readers or writers > self.writers:
            # a reader matched after the sample went out (an estimator started after someone
            # else listened), or the command reader matched its writer after the answer was
            # sent: one side missed a message, so the sample goes out again, the same bytes;
            # the estimator and the controller answer a sample they already answered again,
            # with the same bytes (a second answer to the current sample is counted stale)
            self.pub_sensors.publish(self.sample)
            self.counts["samples_sent_again"] += 1
        self.readers, self.writers = readers, writers
        lost = [peer.name for peer in (self.controller, self.estimator) if self.gone(peer)]
        if lost:
            self.counts["timeouts"] += 1
            self.degraded = True
            self.get_logger().warning(f"{' and '.join(lost)} gone (left the graph or its "
                                      "liveliness lease expired): zero torque until commands "
                                      "come back")
            self.step(0.0)
            if not self.reached_end():
                self.publish_sample()

    def graph_ready(self) -> bool:
        """Someone reads the samples and someone commands torque: the drop may begin."""
        return (self.pub_sensors.get_subscription_count() >= self.listeners
                and self.count_publishers("/hopper/torque_command") > 0)

    def realtime_tick(self) -> None:
        """Keep sim time on the wall clock: a late tick takes the steps it missed (counted)."""
        if self.paused or self.finished or not (self.started or self.graph_ready()):
            self.rt_origin = None
            return
        self.started = True
        now = time.monotonic()
        if self.rt_origin is None:
            self.rt_origin = now - self.sim.t
        behind = int((now - self.rt_origin - self.sim.t) / self.dt)
        if behind > 1:
            self.counts["late_ticks"] += behind - 1
        for _ in range(max(1, min(behind, 20))):
            fresh = self.sim.t - self.cmd_t <= self.timeout
            if not fresh and self.cmd_t > -math.inf:
                self.counts["timeouts"] += 1
                self.cmd_t = -math.inf
                self.get_logger().warning("torque command stale: zero torque",
                                          throttle_duration_sec=2.0)
            self.step(self.cmd if fresh else 0.0)
            if self.reached_end():
                return
            self.publish_sample()
        if behind > 20:  # far behind (e.g. the machine stalled): start the clock again
            self.rt_origin = now - self.sim.t

    def on_reset(self, _req: Trigger.Request, res: Trigger.Response) -> Trigger.Response:
        self.reset()
        res.success, res.message = True, f"dropped again from {self.drop} m"
        return res

    def on_pause(self, req: SetBool.Request, res: SetBool.Response) -> SetBool.Response:
        self.paused = bool(req.data)
        if not self.paused:
            self.waiting_since = time.monotonic()
            if self.pending is not None:  # answered while paused (else the answer is coming)
                torque, self.pending = self.pending, None
                self.answer(torque)
        res.success, res.message = True, "paused" if self.paused else "running"
        return res

    def publish_diagnostics(self) -> None:
        """Counters and latencies once a second on /diagnostics."""
        bad = self.counts["rejected_nonfinite"] + self.counts["rejected_absurd"]
        values = {**self.gate.stats(), "recorder_holds": str(self.brake.holds),
                  "recorder_given_up": str(self.brake.abandoned), "sim_time": f"{self.sim.t:.6f}",
                  "monotonic_time": f"{time.monotonic():.6f}",
                  "finished": str(self.finished).lower()}
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if bad or self.counts["timeouts"] else DiagnosticStatus.OK,
            name="hopper/plant", hardware_id="simulation",
            message=f"t = {self.sim.t:.3f} s, {bad} commands rejected",
            values=[KeyValue(key=k, value=v) for k, v in values.items()])
        self.pub_diag.publish(DiagnosticArray(header=rc.header(self.sim.t), status=[status]))


def main(args: list[str] | None = None) -> None:
    spin(Plant, args)
