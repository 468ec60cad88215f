"""``ros2 run hopper_control controller``: /hopper/state -> /hopper/torque_command."""

from __future__ import annotations

import time

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from hopper_control.cycle import CycleTracker, HopLedger
from hopper_control.laws import LawConfig, TorqueController
from hopper_msgs.msg import HopperState, HopSummary, PlantInfo, TorqueCommand
from hopper_runtime.codecs import COMMAND, FRAME_ID, STATE, to_stamp
from hopper_runtime.loop import HotPublisher
from hopper_runtime.node import (
    FirstAnswerHold,
    declare,
    declare_lease,
    fail,
    live_qos_policies,
    spin,
    stream_qos,
)
from hopper_sim.model import Phase, State
from hopper_sim.node_params import declare_model
from hopper_sim.params import ParameterError

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
TUNABLE = ("taubar", "kp", "kd", "target_apex", "height_gain", "raibert_step")


class Controller(Node):
    def __init__(self, **options) -> None:
        super().__init__("controller", **options)
        try:
            self.params = declare_model(self)
            d = LawConfig()
            cfg = LawConfig(law=declare(self, "law", d.law, "paper | raibert | height"),
                            **{k: declare(self, k, getattr(d, k), f"law parameter {k}",
                                          read_only=False) for k in TUNABLE})
            self.timeout = declare(self, "state_timeout", 0.02, "realtime and hardware: no "
                                   "state for this long -> zero torque [s]", 0.001, 10.0)
            lease = declare_lease(self)
            self.hold = FirstAnswerHold(self)
            self.core = TorqueController(self.params, cfg)
        except (ParameterError, ValueError) as exc:
            fail(self, exc)
        self.add_on_set_parameters_callback(self.on_set)
        # the state stream is the hot path: served outside the executor (hopper_runtime.loop),
        # as CDR bytes (hopper_runtime.wire); the cycle's events come from it too (cycle.py).
        # Its reader first: a lockstep plant starts once it sees the command writer
        self.hot_subscriptions = [
            self.create_subscription(HopperState, "/hopper/state", self.on_state, QOS,
                                     raw=True)]
        self.pub_cmd = HotPublisher(self.create_publisher(TorqueCommand, "/hopper/torque_command",
                                                          stream_qos(lease)))
        # latched history: a late joiner (the launcher, a recorder: a lockstep run is fast)
        # still gets every hop; its liveliness lease tells a lockstep plant that this process
        # lives (hopper_sim.peers)
        self.pub_hop = self.create_publisher(HopSummary, "/hopper/hop_summary", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL, **live_qos_policies(lease)))
        # a lockstep plant's time stands still while it waits: the state timeout counts sample
        # time there and so cannot expire; in realtime and on hardware it counts wall time
        self.lockstep = True
        self.create_subscription(PlantInfo, "/hopper/plant_info", self.on_plant_info, QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.create_timer(0.01, self.watchdog)
        self.last_state: float | None = None  # wall time of the newest state
        self.t_last = 0.0  # s, stamp of the newest state
        self.cycle = CycleTracker()
        self.ledger = HopLedger(self.params.r)

    def on_set(self, changes) -> SetParametersResult:
        """Gains change while running; a bad value is refused with its allowed range."""
        try:
            self.core.reconfigure(self.core.cfg.replace(
                **{p.name: p.value for p in changes if p.name in TUNABLE}))
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def on_plant_info(self, msg: PlantInfo) -> None:
        self.lockstep = msg.plant == PlantInfo.SIMULATION and msg.timing_mode == "lockstep"

    def on_state(self, data: bytes) -> None:
        """One command per state sample (HopperState CDR), stamped with the sample's stamp; the
        sample's cycle event (if any) acts first, as the estimator publishes it first."""
        if self.hold.holds(self.pub_cmd):  # every reader of the first answer listens first
            return
        sec, nanosec, frame, phase, z, zdot, p, pdot, hop = STATE.decode(data)
        t = sec + nanosec * 1e-9
        if t == self.t_last and self.last_state is not None:  # sent again: the same answer
            self.pub_cmd.publish(self.last_cmd)
            return
        self.last_state = time.monotonic()
        self.t_last = t
        kind = self.cycle.update(Phase(phase), zdot)
        if kind is not None:
            self.core.on_event(kind.name, z - self.params.l0, State(z, zdot, p, pdot))
            done = self.ledger.event(kind, t, hop, z, zdot)
            if done is not None:
                self.publish_hop(done, sec, nanosec, frame)
        tau = self.core.torque(Phase(phase), p, pdot)
        self.last_cmd = COMMAND.encode(sec, nanosec, frame, tau)
        self.pub_cmd.publish(self.last_cmd)
        self.ledger.sample(t, Phase(phase), tau, pdot)

    def publish_hop(self, h, sec: int, nanosec: int, frame: bytes) -> None:
        """A hop is complete at the touchdown that ends it (stamped with that sample)."""
        s = HopSummary(hop=h.hop, apex_height=h.apex_height,
                       touchdown_velocity=h.touchdown_velocity,
                       liftoff_velocity=h.liftoff_velocity, stance_duration=h.stance_duration,
                       flight_duration=h.flight_duration, motor_energy=h.motor_energy,
                       mean_stance_power=h.mean_stance_power, peak_power=h.peak_power,
                       peak_torque=h.peak_torque)
        s.header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame.decode())
        self.pub_hop.publish(s)

    def watchdog(self) -> None:
        """Realtime and hardware: no state for longer than state_timeout -> zero torque (the
        plant or driver limits too). Not in lockstep, where sample time stands still."""
        if self.lockstep or self.last_state is None:
            return
        waited = time.monotonic() - self.last_state
        if waited > self.timeout:
            cmd = TorqueCommand(torque=0.0)
            cmd.header.frame_id = FRAME_ID
            # best guess of the plant's time: last sample stamp plus the wall time since
            cmd.header.stamp = to_stamp(self.t_last + waited)
            self.pub_cmd.publisher.publish(cmd)
            self.get_logger().warning("no state: zero torque", throttle_duration_sec=2.0)


def main(args: list[str] | None = None) -> None:
    spin(Controller, args)
