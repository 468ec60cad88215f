"""Sensor model of the leg: encoder quantisation and potentiometer noise (pure, seedable)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams


@dataclass(frozen=True)
class SensorModel:
    """Default resolutions are those of a plausible rebuild (assumptions, not from the paper)."""

    enabled: bool = True
    motor_counts_per_rev: int = 8192   # motor encoder, counts/rev (2048-line, x4)
    body_resolution: float = 25e-6     # m, planarizer encoder resolution on z
    pot_noise: float = 0.3e-3          # m, potentiometer noise (1 sigma) on the leg length
    seed: int = 1


class SensorSampler:
    """Turns true states into what the leg's sensors report."""

    def __init__(self, params: HopperParams, model: SensorModel, dt: float) -> None:
        self.params, self.model, self.dt = params, model, dt
        self.rng = np.random.default_rng(model.seed)
        self._theta_prev: float | None = None

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.model.seed)
        self._theta_prev = None

    def sample(self, x: State, phase: Phase) -> tuple[float, float, float, float]:
        """(body_height, actuator_length, motor_velocity, leg_length) in m, m, rad/s, m."""
        prm, m = self.params, self.model
        theta = x.p / prm.r
        leg = x.z if phase == Phase.STANCE else prm.l0
        if not m.enabled:
            return x.z, x.p, x.pdot / prm.r, leg
        step = 2.0 * math.pi / m.motor_counts_per_rev
        theta_q = math.floor(theta / step + 0.5) * step
        prev = self._theta_prev if self._theta_prev is not None else theta_q
        self._theta_prev = theta_q
        omega = (theta_q - prev) / self.dt  # encoder differencing, as a simple drive does
        z_q = math.floor(x.z / m.body_resolution + 0.5) * m.body_resolution
        leg_n = leg + float(self.rng.normal(0.0, m.pot_noise))
        return z_q, theta_q * prm.r, omega, leg_n
