"""Phase and velocity estimation from the leg's sensors (pure; no ROS).

Two small Kalman filters with model-based prediction: the body height uses the known ballistic
flight and the spring force in stance; the actuator uses the reported applied torque. Phase changes
need the estimated height past ``l0`` *and* the velocity pointing the right way, and a phase must
last ``min_dwell`` before it may end, so sensor noise cannot produce a second touchdown in a hop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hopper_control.cycle import CycleTracker, EventKind
from hopper_sim.model import Phase
from hopper_sim.params import HopperParams


class Estimate(NamedTuple):
    t: float
    phase: Phase
    z: float
    zdot: float
    p: float
    pdot: float
    hop: int


@dataclass(frozen=True)
class EstimatorConfig:
    z_noise: float = 10e-6      # m, 1 sigma of the body-height measurement (quantisation)
    p_noise: float = 2e-6       # m, 1 sigma of the actuator-length measurement
    accel_noise_stance: float = 3.0   # m/s^2, model error of the stance prediction
    accel_noise_flight: float = 0.3   # m/s^2, model error in flight
    accel_noise_p: float = 2.0        # m/s^2 on the actuator
    min_dwell: float = 0.02     # s, shortest phase that may end


class _KF:
    """Position/velocity Kalman filter with a known acceleration input (scalar arithmetic: it
    runs once per sample in the hot loop)."""

    def __init__(self, r: float) -> None:
        self.x = [0.0, 0.0]
        self.P = [1e-6, 0.0, 1.0]  # p00, p01, p11
        self.r = r ** 2
        self.ready = False

    def step(self, meas: float, acc: float, dt: float, q: float) -> None:
        if not self.ready:
            self.x = [meas, 0.0]
            self.ready = True
            return
        x0, x1 = self.x
        p00, p01, p11 = self.P
        # predict: F = [[1, dt], [0, 1]], G = [dt^2/2, dt]
        x0 += dt * x1 + 0.5 * dt * dt * acc
        x1 += dt * acc
        g0, g1, qq = 0.5 * dt * dt, dt, q * q
        p00, p01, p11 = (p00 + 2 * dt * p01 + dt * dt * p11 + g0 * g0 * qq,
                         p01 + dt * p11 + g0 * g1 * qq, p11 + g1 * g1 * qq)
        # update with the position measurement
        s = p00 + self.r
        k0, k1 = p00 / s, p01 / s
        innov = meas - x0
        self.x = [x0 + k0 * innov, x1 + k1 * innov]
        self.P = [p00 - k0 * p00, p01 - k0 * p01, p11 - k1 * p01]


class PhaseEstimator:
    """Feed :meth:`update` every sensor sample; it returns the estimate and any events."""

    def __init__(self, params: HopperParams, config: EstimatorConfig | None = None) -> None:
        self.params = params
        self.cfg = config or EstimatorConfig()
        self.reset()

    def reset(self) -> None:
        self.kz = _KF(self.cfg.z_noise)
        self.kp = _KF(self.cfg.p_noise)
        self.phase = Phase.FLIGHT
        self.phase_since = -np.inf
        self.hop = 0
        self.t_prev: float | None = None
        self.cycle = CycleTracker()  # BOTTOM and APEX from the phase and the velocity

    def update(self, t: float, z: float, p: float, torque: float
               ) -> tuple[Estimate, list[tuple[EventKind, Estimate]]]:
        prm, cfg = self.params, self.cfg
        dt = 0.0 if self.t_prev is None else t - self.t_prev
        self.t_prev = t
        zh, zdh = self.kz.x
        ph, pdh = self.kp.x
        if self.phase == Phase.STANCE:
            f_s = prm.k * (prm.s0 - zh + ph) + prm.c * (pdh - zdh)
            acc_z = (f_s - prm.m_bn * prm.g) / prm.m_bn
            q = cfg.accel_noise_stance
        else:
            f_s = prm.k * (prm.s0 - prm.l0 + ph) + prm.c * pdh
            acc_z = -prm.g
            q = cfg.accel_noise_flight
        acc_p = (prm.eta * torque / prm.r - f_s) / prm.alpha
        if not self.kz.ready:  # (re)started mid-run: take the phase the height says
            self.phase = Phase.STANCE if z < prm.l0 - 1e-3 else Phase.FLIGHT
            self.cycle.reset(self.phase)
        if dt > 0 or not self.kz.ready:
            self.kz.step(z, acc_z, dt, q)
            self.kp.step(p, acc_p, dt, cfg.accel_noise_p)
        zh, zdh = self.kz.x
        ph, pdh = self.kp.x
        dwell = t - self.phase_since >= cfg.min_dwell
        if self.phase == Phase.FLIGHT and zh <= prm.l0 and zdh < 0 and dwell:
            self.phase, self.phase_since = Phase.STANCE, t
            self.hop += 1
        elif self.phase == Phase.STANCE and zh >= prm.l0 and zdh > 0 and dwell:
            self.phase, self.phase_since = Phase.FLIGHT, t
        est = self._est(t)
        kind = self.cycle.update(self.phase, zdh)
        return est, ([] if kind is None else [(kind, est)])

    def _est(self, t: float) -> Estimate:
        return Estimate(t, self.phase, self.kz.x[0], self.kz.x[1], self.kp.x[0], self.kp.x[1],
                        self.hop)
