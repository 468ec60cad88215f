"""Physics facts of the hybrid model and its exact simulator."""

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hopper_sim import model
from hopper_sim.hybrid import LOCK, STUCK, HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams, ParameterError, params_from_yaml
from hopper_sim.reference import paper_torque, simulate_reference
from hopper_sim.simulate import simulate_paper

TABLE1 = HopperParams()


def test_alpha_is_computed_not_table_value():
    assert_allclose(TABLE1.alpha, 2.7e-4 / (0.005 / (2 * math.pi)) ** 2 + 0.25)
    assert TABLE1.alpha > 400  # erratum 1: Table 1's 0.34 is J/r
    assert_allclose(TABLE1.mu, 0.5 / 10.25)


@pytest.mark.parametrize("field,value,match", [
    ("m_b", -1.0, r"m_b = -1.0: allowed range is \(0, inf\)"),
    ("lead", 0.0, r"lead = 0.0: allowed range is \(0, inf\)"),
    ("l0", 0.7, r"l0 = 0.7: allowed range is \(0, 0.608\)"),
    ("eta", 1.5, r"eta = 1.5: allowed range is \(0, 1\]"),
    ("c", float("nan"), r"c = nan: must be a finite number"),
])
def test_bad_parameters_name_themselves(field, value, match):
    with pytest.raises(ParameterError, match=match):
        TABLE1.replace(**{field: value})


def test_drop_below_leg_length_is_refused():
    sim = HybridSimulator(TABLE1)
    with pytest.raises(ModelError, match="below the leg length"):
        sim.reset(State(0.5, 0.0, 0.0, 0.0), Phase.FLIGHT)
    with pytest.raises(ModelError, match="drop_height"):
        simulate_paper(TABLE1, LawConfig(), 0.5, 1.0)


def test_yaml_wildcard_and_node_sections(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    m_b: 8.0\n    k: 3000.0\n"
                 "plant:\n  ros__parameters:\n    k: 3500.0\n    control_rate: 500.0\n")
    p = params_from_yaml(f, "plant")
    assert (p.m_b, p.k) == (8.0, 3500.0)
    f.write_text("m_b: -2\n")
    with pytest.raises(ParameterError, match="m_b"):
        params_from_yaml(f)


@pytest.mark.parametrize("omega", [-400.0, -150.0, -1.0, 0.0, 1.0, 150.0, 280.0, 400.0])
def test_torque_limits_every_quadrant(omega):
    th, wh = TABLE1.tau_hat, TABLE1.omega_hat
    lo, hi = model.torque_limits(omega, TABLE1)
    if omega >= 0:  # first quadrant drops with speed, fourth is the stall torque
        assert_allclose([lo, hi], [-th, th * (1 - omega / wh)])
    else:  # second quadrant: stall torque; third drops with (negative) speed
        assert_allclose([lo, hi], [-th * (1 + omega / wh), th])
    for cmd in (-10.0, -1.0, 0.0, 1.0, 10.0):
        sat = model.saturate(cmd, omega, TABLE1)
        assert lo - 1e-15 <= sat <= hi + 1e-15
    assert model.saturate(float("nan"), omega, TABLE1) == 0.0


def test_stance_law_is_inside_the_limits():
    for taubar in (0.2, 1.0, 1.7):
        for omega in np.linspace(0, TABLE1.omega_hat, 7):
            tau = taubar * (1 - omega / TABLE1.omega_hat)
            assert model.saturate(tau, omega, TABLE1) == pytest.approx(tau)


def test_applied_torque_stays_in_the_envelope_under_wild_commands():
    sim = HybridSimulator(TABLE1)
    sim.reset(State(0.66, 0.0, 0.0, 0.0))
    rng = np.random.default_rng(3)
    for _ in range(1500):
        sim.set_input(float(rng.uniform(-6, 6)))
        sim.advance(1e-3)
        omega = sim.y[3] / TABLE1.r
        lo, hi = model.torque_limits(omega, TABLE1)
        assert lo - 1e-9 <= sim.applied_torque() <= hi + 1e-9
    assert abs(sim.ledger.balance(sim.energy())) < 1e-8


def _conservative():
    return TABLE1.replace(F_p=0.0, F_z=0.0, F_a=0.0, c=0.0)


def test_energy_conserved_without_friction_damping_torque():
    prm = _conservative()
    sim = HybridSimulator(prm)
    sim.reset(State(0.70, 0.0, 0.0, 0.0))
    e0 = sim.energy()
    sim.advance(8.0)
    led = sim.ledger
    assert sim.hops >= 10
    assert led.motor_work == 0.0 and led.damping_loss == 0.0 and led.friction_loss == 0.0
    # all that is lost is lost at the impacts, and nothing else drifts
    assert abs(sim.energy() + led.touchdown_loss + led.liftoff_loss + led.lock_loss
               + led.stop_loss - e0) / e0 < 1e-9


def test_energy_conserved_through_the_flight_phase_exactly():
    prm = _conservative()
    sim = HybridSimulator(prm)
    sim.reset(State(0.90, 0.3, 0.0, 0.0))
    e0 = sim.energy()
    sim.advance(0.05)
    assert sim.phase == Phase.FLIGHT
    assert abs(sim.energy() - e0) / e0 < 1e-12


def test_touchdown_loss_is_mu_kinetic_energy_and_liftoff_momentum():
    sim = HybridSimulator(TABLE1)
    sim.reset(State(0.75, 0.0, 0.0, 0.0))
    td = lo = None
    while td is None or lo is None:
        before_td = sim.ledger.touchdown_loss
        for ev in sim.advance(1e-3):
            if ev.kind == "touchdown" and td is None:
                td = (ev, sim.ledger.touchdown_loss - before_td)
            if ev.kind == "liftoff" and lo is None:
                lo = ev
    ev, loss = td
    e_kin = model.kinetic_energy(ev.before, Phase.FLIGHT, TABLE1)
    assert ev.before.pdot == 0.0  # nut on its stop: the paper's assumption holds
    assert_allclose(loss, TABLE1.mu * e_kin, rtol=1e-12)
    assert_allclose(ev.after.zdot, ev.before.zdot)  # body velocity kept
    # liftoff with the nut on its stop: zdot+ = (1 - mu) zdot-
    assert_allclose(lo.after.zdot, (1 - TABLE1.mu) * lo.before.zdot, rtol=1e-12)


def test_liftoff_full_momentum_balance():
    x = State(TABLE1.l0, 2.0, 0.02, 0.3)
    x1 = model.liftoff(x, TABLE1)
    a, mn = TABLE1.alpha, TABLE1.m_n
    # p-momentum and total vertical momentum are conserved
    assert_allclose(a * x1.pdot - mn * x1.zdot, a * x.pdot - mn * x.zdot)
    assert_allclose(TABLE1.m_bnt * x1.zdot - mn * x1.pdot, TABLE1.m_bn * x.zdot - mn * x.pdot)
    assert_allclose(x1.zdot, (1 - TABLE1.mu) * x.zdot, rtol=2e-5)  # the paper's limit


def test_touchdown_time_located_to_a_microsecond_inside_a_control_period():
    h = 0.70
    sim = HybridSimulator(TABLE1)
    sim.reset(State(h, 0.0, 0.0, 0.0))
    # nut on its stop: the whole leg falls with g plus the planarizer friction
    acc = TABLE1.g - TABLE1.F_z / TABLE1.m_bnt  # falling: the planarizer friction brakes
    t_exact = math.sqrt(2 * (h - TABLE1.l0) / acc)
    events = []
    while not events:
        events = [e for e in sim.advance(1e-3) if e.kind == "touchdown"]
    assert abs(events[0].t - t_exact) < 1e-6
    assert abs(events[0].t - t_exact) < 1e-10  # in fact to rounding
    assert events[0].t % 1e-3 > 1e-5  # inside the period, not on its grid


def test_zero_torque_drop_comes_to_rest_on_its_spring():
    sim = HybridSimulator(TABLE1)
    sim.reset(State(0.70, 0.0, 0.0, 0.0))
    sim.advance(20.0)
    n_events = len(sim.events)
    sim.advance(10.0)
    assert len(sim.events) == n_events  # at rest: no more events at all
    assert n_events < 60
    assert sim.phase == Phase.STANCE and sim.mode_key[1] == STUCK
    x = sim.state
    assert x.zdot == 0.0 and x.pdot == 0.0 and abs(x.p - TABLE1.p_min) < 1e-12
    static = TABLE1.s0 - TABLE1.m_bn * TABLE1.g / TABLE1.k
    assert abs(x.z - static) <= (TABLE1.F_p + TABLE1.F_z) / TABLE1.k + 1e-12
    assert abs(sim.ledger.balance(sim.energy())) < 1e-9


def test_too_weak_a_stance_push_ends_at_rest_on_the_leg_stop_not_in_an_event_storm():
    rows, sim = simulate_paper(TABLE1, LawConfig(taubar=0.6), 0.70, 12.0)
    assert sim.phase == Phase.STANCE and sim.mode_key[1] == LOCK
    assert len(sim.events) < 400
    assert rows[-1].apex_height - TABLE1.l0 < 1e-3


@pytest.mark.parametrize("taubar", [0.9, 1.2, 1.5])
def test_agrees_with_independent_slow_integrator_over_ten_hops(taubar):
    gains = LawConfig(taubar=taubar)
    rows, _ = simulate_paper(TABLE1, gains, 0.70, 6.0)
    ref = simulate_reference(TABLE1, State(0.70, 0.0, 0.0, 0.0), 6.0,
                             paper_torque(TABLE1, taubar, gains.kp, gains.kd), rtol=1e-10)
    apex = [x.z for t, k, x in ref.events if k == "apex"]
    td = [t for t, k, x in ref.events if k == "touchdown"]
    lo = [t for t, k, x in ref.events if k == "liftoff"]
    assert len(rows) >= 10
    for i, row in enumerate(rows[:10]):
        assert abs(row.apex_height - apex[i]) < 1e-6
        assert abs(row.stance_duration - (lo[i] - td[i])) < 1e-6


def test_steady_hopping_at_the_default_operating_point():
    rows, sim = simulate_paper(TABLE1, LawConfig(), 0.70, 20.0)
    last = rows[-5:]
    apexes = [r.apex_height for r in last]
    assert max(apexes) - min(apexes) < 1e-3
    r = rows[-1]
    assert 0.12 < r.stance_duration < 0.2  # paper: about 0.15 s
    assert 8.0 < r.motor_energy < 16.0  # paper: about 10-12 J
    assert abs(sim.ledger.balance(sim.energy())) < 1e-8


def test_per_hop_peak_torque_includes_the_touchdown_instant():
    """The stance torque peaks just after touchdown (the spring drives the nut back, omega < 0,
    so the paper law gives more than taubar). simulate_paper's peak must agree with a run
    sampled every 10 us; it used to start from the torque up to 10 ms into the stance and read
    1.247 Nm for hop 2 where 1.305 Nm is right."""
    prm, g = HopperParams(), LawConfig(taubar=1.2)
    rows, _ = simulate_paper(prm, g, 0.7, 2.0)
    sim = HybridSimulator(prm, TorqueLaw.paper(prm, g.taubar, g.kp, g.kd, p_ref=prm.p_min))
    sim.reset(State(0.7, 0.0, prm.p_min, 0.0))
    peaks, cur = [], None
    while sim.t < 2.0:
        for e in sim.advance(1e-5):
            if e.kind == "touchdown":
                cur = 0.0
            elif e.kind == "liftoff" and cur is not None:
                peaks.append(cur)
                cur = None
        if cur is not None and sim.phase == Phase.STANCE:
            cur = max(cur, abs(sim.applied_torque()))
    assert len(rows) >= 3
    for r, ref in zip(rows[1:], peaks[1:]):  # hop 1 starts from rest: its peak is taubar
        assert r.peak_torque == pytest.approx(ref, abs=2e-3)
        assert r.peak_torque > g.taubar + 0.05


@pytest.mark.parametrize("phase", [Phase.FLIGHT, Phase.STANCE])
def test_inside_one_mode_the_engine_is_the_matrix_exponential_of_the_model(phase):
    """Oracle: the affine closed loop built from model.derivative alone (no engine code), its
    exact solution expm(A t) y0 by scipy, against the engine over one mode's run (no
    friction, no stop, the law inside the eq. 3 envelope: no guard is crossed)."""
    from scipy.linalg import expm

    prm = TABLE1.replace(F_p=0.0, F_z=0.0, F_a=0.0)
    kp, kd, p_ref = 40.0, 2.0, 0.012
    law = TorqueLaw.paper(prm, 0.5, kp, kd, p_ref=p_ref)
    x0 = State(0.90, -0.5, 0.010, 0.02) if phase == Phase.FLIGHT else State(0.55, 0.3, 0.01, 0.0)

    def f(y):  # ydot of the augmented state [z, zdot, p, pdot, 1] from the model
        x = State(*y[:4])
        tau = float(law.vector(phase)[:5] @ y)
        return np.array([*model.derivative(x, tau, phase, prm), 0.0])

    y0 = np.array([*x0, 1.0])
    # affine: f(y) = B y + c, c the model's constant forces; A = B with c added to the column
    # of the 1, so A e_j = f(e_j) - f(0) for the state and f(e_4) for the 1
    f0 = f(np.zeros(5))
    A = np.column_stack([f(np.eye(5)[j]) - (f0 if j < 4 else 0.0) for j in range(5)])
    sim = HybridSimulator(prm, law)
    sim.reset(x0, phase)
    t = 0.15 if phase == Phase.FLIGHT else 0.02
    assert sim.advance(t) == [] and sim.mode_key[3] == "law"
    assert_allclose(np.array(sim.state), (expm(A * t) @ y0)[:4], rtol=0, atol=1e-12)


def test_the_first_simulator_of_a_process_loads_every_entry_point_of_the_engine():
    """No compiled entry point loads in the middle of a run: the first one loaded at a run's
    first touchdown (its first mode built) stalled a realtime loop for 40-100 ms. In a fresh
    interpreter, once one simulator exists, hopping through touchdowns and liftoffs under a
    held torque and the paper's law adds no overload to any of the engine's dispatchers."""
    import subprocess
    import sys

    script = """
from numba.core.registry import CPUDispatcher
from hopper_sim import _engine as eng
from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.model import State
from hopper_sim.params import HopperParams

def loaded():
    return {n: len(f.overloads) for n in dir(eng)
            if isinstance(f := getattr(eng, n), CPUDispatcher)}

prm = HopperParams()
sim = HybridSimulator(prm)
before = loaded()
sim.reset(State(0.75, 0.0, prm.p_min, 0.0))
for i in range(1500):
    sim.set_input(0.0 if i < 300 else 0.6)
    sim.advance(0.001)
law = HybridSimulator(prm, TorqueLaw.paper(prm, 1.2, 80.0, 10.0))
law.reset(State(0.75, 0.0, prm.p_min, 0.0))
law.advance(1.5)
assert sim.hops >= 1 and law.hops >= 2, (sim.hops, law.hops)
after = loaded()
print({n: (before[n], after[n]) for n in after if after[n] != before[n]})
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "{}", out.stdout
