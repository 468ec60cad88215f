"""``ros2 run hopper_control controller``: /hopper/state -> /hopper/torque_command."""

from __future__ import annotations

import time

from hopper_msgs.msg import HopperState, HopSummary, PhaseEvent, TorqueCommand
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hopper_control.laws import LawConfig, TorqueController
from hopper_sim.model import Phase, State
from hopper_sim.node_params import (STREAM_QOS, ParameterError, declare, declare_model, fail,
                                    spin)
from hopper_sim.ros_convert import COMMAND, FRAME_ID, STATE, from_stamp, to_stamp

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
EVENT_NAMES = {PhaseEvent.TOUCHDOWN: "TOUCHDOWN", PhaseEvent.BOTTOM: "BOTTOM",
               PhaseEvent.LIFTOFF: "LIFTOFF", PhaseEvent.APEX: "APEX"}
TUNABLE = ("taubar", "kp", "kd", "target_apex", "height_gain", "raibert_step")


class Controller(Node):
    def __init__(self) -> None:
        super().__init__("controller")
        try:
            self.params = declare_model(self)
            d = LawConfig()
            cfg = LawConfig(law=declare(self, "law", d.law, "paper | raibert | height"),
                            **{k: declare(self, k, getattr(d, k), f"law parameter {k}",
                                          read_only=False) for k in TUNABLE})
            self.timeout = declare(self, "state_timeout", 0.02, "no state -> zero torque [s]",
                                   0.001, 10.0)
            self.core = TorqueController(self.params, cfg)
        except (ParameterError, ValueError) as exc:
            fail(self, exc)
        self.add_on_set_parameters_callback(self.on_set)
        self.pub_cmd = self.create_publisher(TorqueCommand, "/hopper/torque_command",
                                             STREAM_QOS)
        # latched history: a late joiner (launcher, recorder) still gets every hop
        self.pub_hop = self.create_publisher(HopSummary, "/hopper/hop_summary", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        # state and events are the hot path: served outside the executor (node_params.spin);
        # states and commands go as CDR bytes (hopper_sim.wire)
        self.hot_subscriptions = [
            self.create_subscription(HopperState, "/hopper/state", self.on_state, QOS, raw=True),
            self.create_subscription(PhaseEvent, "/hopper/events", self.on_event, QOS)]
        self.create_timer(0.01, self.watchdog)
        self.last_state = time.monotonic()
        self.hop: dict = {}
        self.t_prev = None
        self.p_last = self.params.p_min  # m, actuator length of the newest state sample

    def on_set(self, changes) -> SetParametersResult:  # noqa: ANN001
        """Gains change while running; a bad value is refused with its allowed range."""
        cfg = LawConfig(**{**self.core.cfg.__dict__, **{p.name: p.value for p in changes
                                                       if p.name in TUNABLE}})
        try:
            cfg.validate(self.params)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.core.cfg = cfg
        if any(p.name == "taubar" for p in changes):
            self.core.taubar = cfg.taubar
        return SetParametersResult(successful=True)

    def on_state(self, data: bytes) -> None:
        """One command per state sample (HopperState CDR), stamped with the sample's stamp."""
        self.last_state = time.monotonic()
        sec, nanosec, frame, phase, _z, _zdot, p, pdot, _hop = STATE.decode(data)
        self.p_last = p
        tau = self.core.torque(Phase(phase), p, pdot)
        self.pub_cmd.publish(COMMAND.encode(sec, nanosec, frame, tau))
        t = sec + nanosec * 1e-9
        if phase == HopperState.STANCE and "t_td" in self.hop and "t_lo" not in self.hop:
            power = tau * pdot / self.params.r
            dt = 0.0 if self.t_prev is None else t - self.t_prev
            self.hop["energy"] += power * dt
            self.hop["peak_power"] = max(self.hop["peak_power"], power)
            self.hop["peak_torque"] = max(self.hop["peak_torque"], abs(tau))
        self.t_prev = t

    def on_event(self, msg: PhaseEvent) -> None:
        name = EVENT_NAMES.get(msg.event, "")
        t = from_stamp(msg.header.stamp)
        # the event carries z, zdot, pdot; p comes from the state sample published with it
        self.core.on_event(name, msg.body_height - self.params.l0,
                           State(msg.body_height, msg.body_velocity, self.p_last,
                                 msg.actuator_velocity))
        h = self.hop
        if name == "TOUCHDOWN":
            if "apex" in h:
                stance = h["t_lo"] - h["t_td"]
                s = HopSummary(hop=h["hop"], apex_height=h["apex"],
                               touchdown_velocity=h["v_td"], liftoff_velocity=h["v_lo"],
                               stance_duration=stance, flight_duration=t - h["t_lo"],
                               motor_energy=h["energy"], mean_stance_power=h["energy"] / stance,
                               peak_power=h["peak_power"], peak_torque=h["peak_torque"])
                s.header = msg.header
                self.pub_hop.publish(s)
            self.hop = {"hop": msg.hop, "t_td": t, "v_td": msg.body_velocity, "energy": 0.0,
                        "peak_power": 0.0, "peak_torque": 0.0}
        elif name == "LIFTOFF" and "t_td" in h:
            h.update(t_lo=t, v_lo=msg.body_velocity)
        elif name == "APEX" and "t_lo" in h:
            h["apex"] = msg.body_height

    def watchdog(self) -> None:
        """No state for longer than state_timeout: command zero torque (the plant limits too)."""
        if time.monotonic() - self.last_state > self.timeout:
            cmd = TorqueCommand(torque=0.0)
            cmd.header.frame_id = FRAME_ID
            # best guess of the plant's time: last sample stamp plus the wall time since
            cmd.header.stamp = to_stamp((self.t_prev or 0.0) + time.monotonic() - self.last_state)
            self.pub_cmd.publish(cmd)
            self.get_logger().warning("no state: zero torque", throttle_duration_sec=2.0)


def main(args: list[str] | None = None) -> None:
    spin(Controller, args)
