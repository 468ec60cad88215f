from pathlib import Path

import pytest
import yaml

from hopper_design.catalog import CatalogError, load, parse
from hopper_design.search import best_per_motor, one_stance, params_for, search
from hopper_sim.law_config import LawConfig
from hopper_sim.params import HopperParams
from hopper_sim.simulate import simulate_paper

CATALOG = Path(__file__).resolve().parents[1] / "config" / "catalog.yaml"


@pytest.fixture(scope="module")
def ranked():
    return load(CATALOG), search(load(CATALOG))


def _pick(cands, motor, screw="5 mm/rev", spring="4 kN/m", length=0.12):
    return next(c for c in cands if c.motor.name.startswith(motor) and
                c.screw.name.startswith(screw) and c.spring.name.startswith(spring) and
                c.length.length == length)


def test_the_papers_components_are_table_1(ranked):
    cat, cands = ranked
    c = _pick(cands, "brushed 80 W")
    prm = params_for(HopperParams(), cat, c.motor, c.screw, c.length, c.spring)
    for name, value in HopperParams().as_dict().items():
        assert getattr(prm, name) == pytest.approx(value, rel=1e-9), name


def test_one_stance_matches_a_hop_of_the_full_simulation():
    # the search's stance at the cycle's touchdown velocity adds what a hop of the paper's run
    # adds; the run's nut is still returning at touchdown (the search's sits on its stop)
    prm = HopperParams()
    rows, _ = simulate_paper(prm, LawConfig(taubar=1.2), 0.70, 12.0)
    last = rows[-1]
    r = one_stance(prm, last.touchdown_velocity, 1.2)
    assert r["energy"] == pytest.approx(last.motor_energy, rel=0.05)
    assert r["stance_time"] == pytest.approx(last.stance_duration, abs=2e-3)


def test_the_brushless_motor_does_far_worse_on_the_papers_screw_and_spring(ranked):
    _, cands = ranked
    brushed, brushless = _pick(cands, "brushed 80 W"), _pick(cands, "brushless 100 W")
    assert brushed.feasible and brushless.feasible
    assert brushed.energy > 10.0  # the paper: "approx. 10 J"
    assert brushless.energy < 0.2 * brushed.energy
    # why: it never gets near the speeds where it has its power
    assert brushless.speed_fraction < 0.25 and brushed.speed_fraction > 1.0
    assert brushless.mean_power < 0.1 * brushless.motor.peak_power


def test_the_search_ranks_feasible_combinations_by_energy(ranked):
    cat, cands = ranked
    n = len(cat.motors) * sum(len(s.lengths) for s in cat.screws) * len(cat.springs)
    assert len(cands) == n
    feas = [c for c in cands if c.feasible]
    assert feas == cands[:len(feas)] and len(feas) < n  # some screws are too short
    assert all(a.energy >= b.energy for a, b in zip(feas, feas[1:]))
    assert all(c.travel > c.length.stroke for c in cands[len(feas):])
    best = best_per_motor(cands)
    assert best["brushless 100 W, 0.3 kg (the paper's alternative)"].energy < \
        best["brushed 80 W, 1.3 kg (the paper's)"].energy


def test_a_longer_screw_adds_inertia_and_costs_energy(ranked):
    _, cands = ranked
    short = _pick(cands, "brushless 100 W", "2 mm/rev", "2 kN/m", 0.12)
    long_ = _pick(cands, "brushless 100 W", "2 mm/rev", "2 kN/m", 0.20)
    assert long_.energy < short.energy


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["motors"][0].pop("stall_torque"), "missing 'stall_torque'"),
    (lambda d: d["motors"][0].update(source=""), "say where its numbers come from"),
    (lambda d: d["ball_screws"][0].update(efficiency=1.5), r"efficiency = 1.5: allowed range"),
    (lambda d: d["operating_point"].update(touchdown_velocity=1.0), "falling"),
    (lambda d: d.pop("springs"), "non-empty list 'springs'"),
])
def test_a_bad_catalog_names_the_entry_and_field(edit, message):
    data = yaml.safe_load(CATALOG.read_text())
    edit(data)
    with pytest.raises(CatalogError, match=message):
        parse(data)
