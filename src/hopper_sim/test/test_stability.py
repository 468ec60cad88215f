"""The limit cycle's fixed point and Floquet multipliers against long simulations."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams
from hopper_sim.simulate import simulate_paper
from hopper_sim.stability import NoCycleError, ReturnMap, cycle_for_paper_law

PRM = HopperParams()


@pytest.fixture(scope="module")
def cycle():
    return cycle_for_paper_law(PRM, 1.2, 80.0, 10.0)


def test_fixed_point_is_a_fixed_point_and_matches_steady_hopping(cycle):
    assert cycle.residual < 1e-9
    law = TorqueLaw.paper(PRM, 1.2, 80.0, 10.0, p_ref=PRM.p_min)
    assert_allclose(ReturnMap(PRM, law)(cycle.fixed_point), cycle.fixed_point, atol=1e-9)
    rows, _ = simulate_paper(PRM, LawConfig(taubar=1.2, kp=80.0, kd=10.0), 0.70, 90.0)
    assert abs(rows[-1].apex_height - cycle.apex_height) < 1e-4  # long run ends on the cycle
    assert abs(rows[-1].touchdown_velocity - cycle.fixed_point[0]) < 1e-3
    assert cycle.stable


def test_multipliers_predict_the_decay_of_a_small_perturbation(cycle):
    w0 = cycle.fixed_point + np.array([2e-3, 0.0, 0.0])
    law = TorqueLaw.paper(PRM, 1.2, 80.0, 10.0, p_ref=PRM.p_min)
    sim = HybridSimulator(PRM, law)  # one long simulation from the perturbed touchdown
    sim.reset(State(PRM.l0, w0[0], w0[1], w0[2]), Phase.STANCE)
    tds = []
    while len(tds) < 25:
        tds += [np.array([e.before.zdot, e.before.p, e.before.pdot])
                for e in sim.advance(0.1) if e.kind == "touchdown"]
    dev = [np.linalg.norm(w - cycle.fixed_point) for w in tds]
    ratios = [b / a for a, b in zip(dev[5:], dev[6:])]
    lam = np.max(np.abs(cycle.multipliers))
    assert 0.5 < lam < 1.0
    assert_allclose(np.median(ratios), lam, rtol=0.01)
    # and the linearized map predicts the deviation after 20 hops
    pred = np.linalg.matrix_power(cycle.jacobian, 20) @ (w0 - cycle.fixed_point)
    assert_allclose(tds[19] - cycle.fixed_point, pred, rtol=0.05, atol=1e-6)


def test_no_cycle_when_the_hop_dies_out():
    with pytest.raises(NoCycleError):
        cycle_for_paper_law(PRM, 0.3, 80.0, 10.0)
