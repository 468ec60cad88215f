"""A recorded run made in-process the way the plant node makes it: a torque held over each
1 ms period, computed from the sample that starts it, and the sensor model's quantised readings.
"""

from __future__ import annotations

import numpy as np

from hopper_ident.analysis import Run
from hopper_sim import model
from hopper_sim.hybrid import HybridSimulator
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams
from hopper_sim.sensors import SensorModel, SensorSampler

DT = 1e-3


def make_run(params: HopperParams, duration: float, drop: float = 0.70, taubar: float = 1.2,
             kp: float = 80.0, kd: float = 10.0, t0: float = 12.0
             ) -> tuple[Run, np.ndarray]:
    """(run, true states (n, 4)); ``taubar = kp = kd = 0`` gives an unactuated run."""
    sim = HybridSimulator(params)
    sim.reset(State(drop, 0.0, params.p_min, 0.0))
    sampler = SensorSampler(params, SensorModel(), DT)
    n = int(round(duration / DT)) + 1
    rows, truth = [], []
    for k in range(n):
        x = sim.state
        z, p, omega, _leg = sampler.sample(x, sim.phase)
        rows.append((t0 + k * DT, z, p, omega, sim.applied_torque(), float(sim.y[5])))
        truth.append(tuple(x))
        if sim.phase == Phase.STANCE:
            tau = taubar * (1.0 - x.pdot / params.r / params.omega_hat)
        else:
            tau = -kp * (x.p - params.p_min) - kd * x.pdot
        sim.set_input(model.saturate(tau, x.pdot / params.r, params))
        sim.advance(DT)
    a = np.array(rows)
    run = Run(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], None, [], params,
              "simulation")
    return run, np.array(truth)


def make_driver_run(params: HopperParams, duration: float, delay: float = 4e-4,
                    taubar: float = 1.2, kp: float = 80.0, kd: float = 10.0, t0: float = 12.0
                    ) -> tuple[Run, np.ndarray]:
    """A run the way the hardware driver records one: it reads the encoders at t_k, and the
    torque computed from that sample is written ``delay`` later (a write the driver notes on
    /hopper/applied_torque), so the torque before the write still acts for the first part of
    the period. The sample reports the torque last written when it was read. Positions are
    exact (the point is the torque's timing). (run, true states (n, 4))."""
    sim = HybridSimulator(params)
    sim.reset(State(0.70, 0.0, params.p_min, 0.0))
    n = int(round(duration / DT)) + 1
    rows, truth, writes = [], [], []
    last = 0.0
    for k in range(n):
        x = sim.state
        rows.append((t0 + k * DT, x.z, x.p, x.pdot / params.r, last, last))
        truth.append(tuple(x))
        if sim.phase == Phase.STANCE:
            tau = taubar * (1.0 - x.pdot / params.r / params.omega_hat)
        else:
            tau = -kp * (x.p - params.p_min) - kd * x.pdot
        sim.advance(delay)  # the old torque until the write
        last = model.saturate(tau, sim.state.pdot / params.r, params)
        writes.append((t0 + k * DT + delay, last))
        sim.set_input(last)
        sim.advance(DT - delay)
    a = np.array(rows)
    run = Run(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], None, [], params,
              "hardware", np.array(writes))
    return run, np.array(truth)
