"""Torque laws of the hopper (pure; no ROS): the paper's, Raibert's step, closed-loop height."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from hopper_sim.law_config import LAWS, LawConfig
from hopper_sim.model import Phase, State, saturate
from hopper_sim.params import HopperParams

if TYPE_CHECKING:
    from hopper_sim.hybrid import HybridSimulator

TAUBAR_MAX = 0.995  # height law: largest stance torque level, as a fraction of the stall torque
INTEGRATE_BAND = 0.01  # m: the height law corrects its model only this close to the target




class HeightMap:
    """One hop of the exact model, predicted from the current apex state for a grid of stance
    torque levels and inverted per hop: the paper's problem statement (drive the hop-to-hop
    map to a chosen fixed point), solved one step ahead with the model."""

    def __init__(self, params: HopperParams, kp: float, kd: float, n_tau: int = 12) -> None:
        from hopper_sim.hybrid import HybridSimulator, TorqueLaw  # the compiled kernel: only here

        self.params = params
        self.taus = np.linspace(0.0, TAUBAR_MAX * params.tau_hat, n_tau)
        self.sims = [HybridSimulator(params, TorqueLaw.paper(params, tb, kp, kd,
                                                             p_ref=params.p_min))
                     for tb in self.taus]
        # one prediction now, from an apex 0.1 m up: each simulator builds the modes of a hop
        # here, not at the first apex of a run (11 ms against 3 ms for the ones after it)
        self.predict(State(params.l0 + 0.1, 0.0, params.p_min, 0.0))

    def _one_hop(self, sim: HybridSimulator, x: State) -> float:
        prm = self.params
        sim.reset(x)
        lifted = False
        while sim.t < 1.5:
            for ev in sim.advance(0.02):
                if ev.kind == "liftoff":
                    lifted = True
                elif ev.kind == "apex" and lifted:
                    return ev.after.z - prm.l0
        return 0.0

    def predict(self, x: State) -> np.ndarray:
        """Next apex above l0 [m] for every torque level of the grid, from apex state ``x``."""
        prm = self.params
        x = State(max(x.z, prm.l0 + 1e-6), 0.0, max(x.p, prm.p_min), x.pdot)
        return np.maximum.accumulate([self._one_hop(sim, x) for sim in self.sims])

    def taubar_for(self, x: State, desired: float) -> float:
        """Stance torque level whose next apex is ``desired`` [m above l0] from apex ``x``."""
        return float(np.interp(desired, self.predict(x), self.taus))


class TorqueController:
    """Feed it estimates and events; it returns a torque inside eq. 3, always finite."""

    def __init__(self, params: HopperParams, cfg: LawConfig) -> None:
        self.params, self.cfg = params, cfg.check(params)
        self.taubar = cfg.taubar
        self.after_bottom = False
        self.bias = 0.0  # m, integral correction of the map's target (model mismatch)
        self.saturated = False  # the last height-law command was at a torque limit
        self.height_map = HeightMap(params, cfg.kp, cfg.kd) if cfg.law == "height" else None

    def reconfigure(self, cfg: LawConfig) -> None:
        """New gains while running (validated first: a bad value raises and changes nothing).
        Every part of the law takes them: a new taubar is the stance level at once, and new
        flight gains rebuild the height law's one-hop predictor, which models them."""
        old, self.cfg = self.cfg, cfg.check(self.params)
        if cfg.taubar != old.taubar:
            self.taubar = cfg.taubar
        if (cfg.kp, cfg.kd) != (old.kp, old.kd) and self.height_map is not None:
            self.height_map = HeightMap(self.params, cfg.kp, cfg.kd)

    def on_event(self, kind: str, apex_above_l0: float | None = None,
                 state: State | None = None) -> None:
        if kind == "BOTTOM":
            self.after_bottom = True
        elif kind == "LIFTOFF":
            self.after_bottom = False
        elif kind == "APEX" and self.cfg.law == "height" and state is not None:
            apex_above_l0 = state.z - self.params.l0
            if self.height_map is None:
                self.height_map = HeightMap(self.params, self.cfg.kp, self.cfg.kd)
            err = self.cfg.target_apex - apex_above_l0
            # conditional integration (anti-windup): far from the target, or after a saturated
            # hop, the error says how far the motor can move the apex, not how wrong the model is
            if abs(err) < INTEGRATE_BAND and not self.saturated:
                self.bias = float(np.clip(self.bias + self.cfg.height_gain * err, -0.05, 0.05))
            tau_max = TAUBAR_MAX * self.params.tau_hat
            tau = self.height_map.taubar_for(state, self.cfg.target_apex + self.bias)
            self.taubar = min(max(tau, 0.0), tau_max)
            self.saturated = tau <= 1e-9 or tau >= tau_max - 1e-9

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


__all__ = ["LAWS", "HeightMap", "LawConfig", "TorqueController"]
