"""Torque laws of the hopper (pure; no ROS): the paper's, Raibert's step, closed-loop height."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hopper_sim.model import Phase, saturate
from hopper_sim.params import HopperParams

LAWS = ("paper", "raibert", "height")


@dataclass
class LawConfig:
    law: str = "paper"
    taubar: float = 1.2        # Nm, stance torque level (paper; start value for height)
    kp: float = 80.0           # Nm/m, flight PD on p
    kd: float = 10.0           # Nm s/m
    raibert_step: float = 0.03  # m, actuator length step at bottom (raibert)
    raibert_kp: float = 400.0  # Nm/m, high-gain servo of the step
    raibert_kd: float = 20.0   # Nm s/m
    target_apex: float = 0.10  # m above l0 (height)
    height_gain: float = 4.0   # Nm per m of apex error, per hop (height)

    def validate(self, params: HopperParams) -> None:
        if self.law not in LAWS:
            raise ValueError(f"law = {self.law!r}: allowed: {', '.join(LAWS)}")
        if not 0.0 <= self.taubar < params.tau_hat:
            raise ValueError(f"taubar = {self.taubar}: allowed range is [0, {params.tau_hat})")
        for name in ("kp", "kd", "raibert_kp", "raibert_kd", "height_gain"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} = {getattr(self, name)}: allowed range is [0, inf)")
        if not 0.0 <= self.target_apex <= 0.5:
            raise ValueError(f"target_apex = {self.target_apex}: allowed range is [0, 0.5] m")


class TorqueController:
    """Feed it estimates and events; it returns a torque inside eq. 3, always finite."""

    def __init__(self, params: HopperParams, cfg: LawConfig) -> None:
        cfg.validate(params)
        self.params, self.cfg = params, cfg
        self.taubar = cfg.taubar
        self.after_bottom = False

    def on_event(self, kind: str, apex_above_l0: float | None = None) -> None:
        if kind == "BOTTOM":
            self.after_bottom = True
        elif kind == "LIFTOFF":
            self.after_bottom = False
        elif kind == "APEX" and self.cfg.law == "height" and apex_above_l0 is not None:
            err = self.cfg.target_apex - apex_above_l0
            self.taubar = min(max(self.taubar + self.cfg.height_gain * err, 0.0),
                              0.95 * self.params.tau_hat)

    def torque(self, phase: Phase, p: float, pdot: float) -> float:
        prm, c = self.params, self.cfg
        omega = pdot / prm.r
        p_ref = prm.p_min
        if phase == Phase.STANCE and c.law in ("paper", "height"):
            tau = self.taubar * (1.0 - omega / prm.omega_hat)
        elif phase == Phase.STANCE and c.law == "raibert":
            target = p_ref + (c.raibert_step if self.after_bottom else 0.0)
            tau = -c.raibert_kp * (p - target) - c.raibert_kd * pdot
        else:
            tau = -c.kp * (p - p_ref) - c.kd * pdot
        tau = saturate(tau, omega, prm)
        return tau if math.isfinite(tau) else 0.0
