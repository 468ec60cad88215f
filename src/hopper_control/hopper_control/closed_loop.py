"""The graph's loop in one process: plant model at the control rate with its sensor model, the
phase estimator and a torque law, exactly as the nodes chain them (no DDS). Used by tests and
tools to measure estimator accuracy and controller behaviour quickly."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hopper_control.estimator import EstimatorConfig, EventKind, PhaseEstimator
from hopper_control.laws import LawConfig, TorqueController
from hopper_sim.hybrid import HybridSimulator
from hopper_sim.model import State
from hopper_sim.params import HopperParams
from hopper_sim.sensors import SensorModel, SensorSampler


@dataclass
class LoopLog:
    t: list[float] = field(default_factory=list)
    true_phase: list[int] = field(default_factory=list)
    est_phase: list[int] = field(default_factory=list)
    true_zdot: list[float] = field(default_factory=list)
    est_zdot: list[float] = field(default_factory=list)
    true_events: list[tuple[float, str]] = field(default_factory=list)
    est_events: list[tuple[float, str]] = field(default_factory=list)
    apexes: list[float] = field(default_factory=list)   # estimated apex z of each flight
    true_apexes: list[float] = field(default_factory=list)
    torque: list[float] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self.__dict__.items()
                if k not in ("true_events", "est_events")}


def run_closed_loop(params: HopperParams, law: LawConfig, duration: float,
                    drop_height: float = 0.70, rate: float = 1000.0,
                    sensors: SensorModel | None = None,
                    estimator: EstimatorConfig | None = None,
                    on_hop: Callable[[int, TorqueController, HybridSimulator], None] | None = None,
                    ) -> tuple[LoopLog, TorqueController, HybridSimulator]:
    """Run ``duration`` s; ``on_hop(n, controller, sim)`` is called at every estimated apex
    (to change targets or the robot mid-run)."""
    dt = 1.0 / rate
    sim = HybridSimulator(params)
    sim.reset(State(drop_height, 0.0, params.p_min, 0.0))
    sampler = SensorSampler(params, sensors or SensorModel(), dt)
    est = PhaseEstimator(params, estimator)
    ctrl = TorqueController(params, law)
    log = LoopLog()
    n_steps = int(round(duration * rate))
    tau_applied = 0.0
    for k in range(n_steps):
        t = k * dt
        x = sim.state
        z, p, _omega, _leg = sampler.sample(x, sim.phase)
        e, events = est.update(t, z, p, tau_applied)
        for kind, ee in events:
            log.est_events.append((t, kind.name))
            ctrl.on_event(kind.name, ee.z - params.l0, State(ee.z, ee.zdot, ee.p, ee.pdot))
            if kind == EventKind.APEX:
                log.apexes.append(ee.z)
                if on_hop is not None:
                    on_hop(len(log.apexes), ctrl, sim)
        tau = ctrl.torque(e.phase, e.p, e.pdot)
        log.t.append(t)
        log.true_phase.append(int(sim.phase))
        log.est_phase.append(int(e.phase))
        log.true_zdot.append(x.zdot)
        log.est_zdot.append(e.zdot)
        log.torque.append(tau)
        sim.set_input(tau)
        for ev in sim.advance(dt):
            if ev.kind in ("touchdown", "liftoff", "apex", "bottom"):
                log.true_events.append((ev.t, ev.kind.upper()))
            if ev.kind == "apex":
                log.true_apexes.append(ev.after.z)
        tau_applied = sim.applied_torque()
    return log, ctrl, sim


def phase_agreement(log: LoopLog) -> float:
    a = log.arrays()
    return float(np.mean(a["true_phase"] == a["est_phase"]))


def velocity_rms(log: LoopLog) -> float:
    a = log.arrays()
    return float(np.sqrt(np.mean((a["true_zdot"] - a["est_zdot"]) ** 2)))


def match_events(log: LoopLog, kind: str) -> tuple[int, int, float]:
    """(true count, detections matched one-to-one, worst delay [s]) for TOUCHDOWN or LIFTOFF."""
    true = [t for t, k in log.true_events if k == kind]
    found = [t for t, k in log.est_events if k == kind]
    worst = 0.0
    matched = 0
    for tt in true:
        near = [f for f in found if -0.002 <= f - tt <= 0.002]
        if len(near) == 1:
            matched += 1
            worst = max(worst, abs(near[0] - tt))
    return len(true), matched if len(found) == len(true) else -len(found), worst
