"""The cycle's events from the state stream alone, and each hop's figures."""

import pytest

from hopper_control.cycle import CycleTracker, EventKind, HopLedger
from hopper_control.estimator import PhaseEstimator
from hopper_control.laws import LawConfig, TorqueController
from hopper_sim.hybrid import HybridSimulator
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams
from hopper_sim.sensors import SensorModel, SensorSampler

PRM = HopperParams()
F, S = Phase.FLIGHT, Phase.STANCE


def _run(law: str, seconds: float):
    """Sensor model, estimator, law and exact plant at 1 kHz: every estimate with the events
    the estimator gave at its sample."""
    dt = 1e-3
    sim = HybridSimulator(PRM)
    sim.reset(State(0.70, 0.0, PRM.p_min, 0.0))
    sampler = SensorSampler(PRM, SensorModel(seed=4), dt)
    est, ctrl = PhaseEstimator(PRM), TorqueController(PRM, LawConfig(law=law))
    tau_applied, rows = 0.0, []
    for k in range(int(seconds / dt)):
        z, p, _w, _leg = sampler.sample(sim.state, sim.phase)
        e, events = est.update(k * dt, z, p, tau_applied)
        for kind, ee in events:
            ctrl.on_event(kind.name, ee.z - PRM.l0, State(ee.z, ee.zdot, ee.p, ee.pdot))
        rows.append((e, [kind for kind, _ee in events]))
        sim.set_input(ctrl.torque(e.phase, e.p, e.pdot))
        sim.advance(dt)
        tau_applied = sim.applied_torque()
    return rows


@pytest.mark.parametrize("law", ["paper", "raibert"])
def test_the_state_stream_alone_gives_the_estimators_events(law):
    rows = _run(law, 6.0)
    tracker = CycleTracker()
    derived = [tracker.update(e.phase, e.zdot) for e, _ev in rows]
    published = [ev[0] if ev else None for _e, ev in rows]
    assert derived == published
    kinds = [k for k in published if k is not None]
    # drop, then a dozen hops of TOUCHDOWN, BOTTOM, LIFTOFF, APEX in that order
    assert kinds.count(EventKind.TOUCHDOWN) >= 10
    first = kinds.index(EventKind.TOUCHDOWN)
    cycle = [EventKind.TOUCHDOWN, EventKind.BOTTOM, EventKind.LIFTOFF, EventKind.APEX]
    assert kinds[first:first + 12] == cycle * 3


def test_a_tracker_started_mid_hop_waits_for_the_next_phase_change():
    tr = CycleTracker()
    # starts in stance while rising: no BOTTOM (it was missed), no TOUCHDOWN (none seen)
    assert [tr.update(S, v) for v in (0.1, 0.2)] == [None, None]
    assert tr.update(F, 0.5) == EventKind.LIFTOFF
    assert [tr.update(F, v) for v in (0.1, -0.01, -0.2)] == [None, EventKind.APEX, None]
    assert tr.update(S, -1.0) == EventKind.TOUCHDOWN
    assert tr.update(S, 0.0) == EventKind.BOTTOM  # >= 0 counts, once
    assert tr.update(S, 0.3) is None


def test_touchdown_and_bottom_never_fall_on_one_sample():
    tr = CycleTracker()
    tr.update(F, -1.0)
    assert tr.update(S, 0.5) == EventKind.TOUCHDOWN  # a velocity >= 0 at touchdown...
    assert tr.update(S, 0.5) == EventKind.BOTTOM  # ...gives BOTTOM at the next sample


def test_hop_ledger_sums_stance_work_and_completes_at_the_next_touchdown():
    led = HopLedger(r=0.01)
    assert led.event(EventKind.TOUCHDOWN, 1.0, 1, 0.595, -1.5) is None  # no hop before
    t = 1.0
    for _ in range(100):  # 0.1 s of stance at 1 Nm, 0.05 m/s: 5 W
        led.sample(t, S, 1.0, 0.05)
        t += 0.001
    led.sample(t, S, -2.0, 0.0)  # no work, but the largest |torque|
    assert led.event(EventKind.LIFTOFF, t, 1, 0.595, 1.4) is None
    led.sample(t + 0.001, F, 3.0, 1.0)  # flight: not counted
    led.event(EventKind.APEX, 1.25, 1, 0.71, 0.0)
    done = led.event(EventKind.TOUCHDOWN, 1.5, 2, 0.595, -1.45)
    assert done is not None and done.hop == 1
    assert done.apex_height == 0.71 and done.touchdown_velocity == -1.5
    assert done.liftoff_velocity == 1.4
    assert done.stance_duration == pytest.approx(0.1)
    assert done.flight_duration == pytest.approx(1.5 - t)
    # 99 sample intervals of 5 W (the first stance sample has no interval before it)
    assert done.motor_energy == pytest.approx(99 * 0.001 * 5.0)
    assert done.mean_stance_power == pytest.approx(done.motor_energy / 0.1)
    assert done.peak_power == pytest.approx(5.0) and done.peak_torque == 2.0
