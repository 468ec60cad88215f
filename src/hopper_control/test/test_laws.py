"""Torque laws in the in-process closed loop (sensor model + estimator + law + exact plant)."""

import math

import numpy as np
import pytest

from hopper_control.closed_loop import match_events, phase_agreement, run_closed_loop, velocity_rms
from hopper_control.laws import LawConfig, TorqueController
from hopper_sim import model
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams

PRM = HopperParams()


def _settled_from(apexes, target, tol=0.005):
    for i in range(len(apexes)):
        if all(abs(a - target) <= tol for a in apexes[i:]):
            return i + 1
    return None


@pytest.mark.parametrize("law", ["paper", "raibert", "height"])
def test_every_law_stays_inside_eq3_and_finite(law):
    ctrl = TorqueController(PRM, LawConfig(law=law))
    rng = np.random.default_rng(0)
    for _ in range(2000):
        phase = Phase(int(rng.integers(0, 2)))
        # speeds within the no-load speed (0.23 m/s of nut travel), where eq. 3 is not empty
        p, pdot = rng.uniform(-0.05, 0.1), rng.uniform(-0.23, 0.23)
        if rng.random() < 0.1:
            ctrl.on_event("BOTTOM")
        tau = ctrl.torque(phase, p, pdot)
        lo, hi = model.torque_limits(pdot / PRM.r, PRM)
        assert math.isfinite(tau) and lo - 1e-12 <= tau <= hi + 1e-12


def test_bad_law_parameters_name_themselves():
    with pytest.raises(ValueError, match=r"taubar = 2.0: allowed range is \[0, 1.78\)"):
        TorqueController(PRM, LawConfig(taubar=2.0))
    with pytest.raises(ValueError, match="law = 'jump': allowed: paper, raibert, height"):
        TorqueController(PRM, LawConfig(law="jump"))


def test_estimator_targets_in_process_over_20_s():
    log, _, _ = run_closed_loop(PRM, LawConfig(), 20.0)
    assert phase_agreement(log) >= 0.99
    assert velocity_rms(log) <= 0.02
    for kind in ("TOUCHDOWN", "LIFTOFF"):
        n_true, n_matched, worst = match_events(log, kind)
        assert n_true >= 40 and n_matched == n_true and worst <= 0.002


def test_paper_law_hops_steadily_and_raiberts_step_does_not():
    """The paper's finding: a step length change at maximum compression gives no stable
    hopping with this electric actuator; the continuous stance law does."""
    log, _, _ = run_closed_loop(PRM, LawConfig(law="paper"), 15.0)
    paper = [a - PRM.l0 for a in log.true_apexes]
    assert min(paper[-5:]) > 0.1 and max(paper[-5:]) - min(paper[-5:]) < 0.003
    for step in (0.01, 0.03, 0.05):
        log, _, _ = run_closed_loop(PRM, LawConfig(law="raibert", raibert_step=step), 15.0)
        raibert = [a - PRM.l0 for a in log.true_apexes]
        assert raibert[5] < 0.5 * raibert[0]  # it loses height hop after hop
        assert max(raibert[-3:], default=0.0) < 0.005  # and ends with no hopping at all


DROP = PRM.l0 + 0.22  # m: a drop from just above the top of the target range


@pytest.mark.parametrize("target", [0.05, 0.10, 0.15, 0.20])
def test_height_law_reaches_any_target_from_a_drop_within_10_hops(target):
    log, ctrl, _ = run_closed_loop(PRM, LawConfig(law="height", target_apex=target), 8.0,
                                   drop_height=DROP)
    ap = [a - PRM.l0 for a in log.true_apexes]
    assert len(ap) >= 12
    n = _settled_from(ap, target)
    assert n is not None and n <= 10, ap


def test_height_law_does_not_wind_up_while_the_motor_saturates():
    """Climbing from a low drop is limited by the motor (the law saturates for several hops);
    it must then settle on the target without overshooting it by more than the tolerance."""
    log, ctrl, _ = run_closed_loop(PRM, LawConfig(law="height", target_apex=0.15), 10.0)
    ap = [a - PRM.l0 for a in log.true_apexes]
    assert max(ap) <= 0.155 and _settled_from(ap, 0.15) <= 10


def test_height_law_follows_target_changes_while_running():
    def on_hop(n, ctrl, sim):
        if n == 8:
            ctrl.reconfigure(ctrl.cfg.replace(target_apex=0.15))  # up: about 7 mm per hop here
        elif n == 18:
            ctrl.reconfigure(ctrl.cfg.replace(target_apex=0.06))

    log, ctrl, _ = run_closed_loop(PRM, LawConfig(law="height", target_apex=0.10), 17.0,
                                   on_hop=on_hop)
    ap = [a - PRM.l0 for a in log.true_apexes]
    assert _settled_from(ap[:8], 0.10) <= 8  # from the drop, within +-5 mm
    assert _settled_from(ap[8:18], 0.15) <= 10  # after the target went up
    assert len(ap) >= 28 and _settled_from(ap[18:], 0.06) <= 10  # and down again


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_height_law_recovers_after_the_body_mass_changes(factor):
    def on_hop(n, ctrl, sim):
        if n == 8:  # the plant changes; the controller's model does not
            sim.set_params(sim.params.replace(m_b=PRM.m_b * factor))

    log, _, sim = run_closed_loop(PRM, LawConfig(law="height", target_apex=0.10), 12.0,
                                  on_hop=on_hop)
    assert sim.params.m_b == pytest.approx(PRM.m_b * factor)
    ap = [a - PRM.l0 for a in log.true_apexes]
    assert _settled_from(ap[8:], 0.10) <= 10


def test_new_gains_reach_every_part_of_the_height_law():
    from dataclasses import replace

    from hopper_control.laws import HeightMap
    from hopper_sim.model import State

    ctrl = TorqueController(PRM, LawConfig(law="height"))
    apex = State(PRM.l0 + 0.1, 0.0, PRM.p_min + 0.004, 0.0)
    before = ctrl.height_map.predict(apex)
    ctrl.reconfigure(replace(ctrl.cfg, kp=40.0, kd=4.0))
    # the one-hop predictor now models the new flight gains, exactly as one built with them
    np.testing.assert_array_equal(ctrl.height_map.predict(apex),
                                  HeightMap(PRM, 40.0, 4.0).predict(apex))
    assert not np.array_equal(ctrl.height_map.predict(apex), before)
    assert ctrl.torque(Phase.FLIGHT, 0.01, 0.0) == pytest.approx(-40.0 * 0.01)
    with pytest.raises(ValueError, match="taubar = 2.5"):
        ctrl.reconfigure(replace(ctrl.cfg, taubar=2.5))
    assert ctrl.cfg.kp == 40.0 and ctrl.cfg.taubar == 1.2  # a refused change changes nothing
    ctrl.reconfigure(replace(ctrl.cfg, taubar=0.9))
    assert ctrl.taubar == 0.9


def test_the_height_laws_predictor_builds_its_modes_before_the_first_apex():
    """The one-hop predictions of the height law build their simulators' modes when the law is
    made, so that the first apex of a run costs what the others do (a realtime controller
    answers the samples after it late by that much): from the demo's apex (0.116 m above l0)
    the first prediction builds no mode in any of the torque levels' simulators."""
    from hopper_control.laws import HeightMap

    prm = HopperParams()
    hmap = HeightMap(prm, 80.0, 10.0)
    built = [int(sim._store[13][0]) for sim in hmap.sims]
    assert min(built) > 0
    hmap.predict(State(prm.l0 + 0.116, 0.0, prm.p_min, 0.0))
    assert [int(sim._store[13][0]) for sim in hmap.sims] == built
