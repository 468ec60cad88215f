import dataclasses

import numpy as np
import pytest
from ident_synth import make_driver_run, make_run

from hopper_ident.compare import compare, match, measured_hops, model_hops, replay_run
from hopper_ident.replay import (
    ReplayError,
    from_run,
    hop_segments,
    input_lag,
    local_state,
    replay,
    replay_many,
    replay_stepwise,
    require_hops,
    torque_lag,
    with_lag,
)
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams

PRM = HopperParams(F_p=3.5, F_z=2.5, F_a=1.0, c=8.0)


@pytest.fixture(scope="module")
def recorded():
    run, truth = make_run(PRM, 3.0)
    return from_run(run, "synthetic"), truth


def test_the_recorded_torque_replays_the_run_exactly(recorded):
    # sample k+1 reports the torque held over [t_k, t_k+1]: played in from the true state, the
    # model retraces the run to rounding (an off-by-one in that convention misses by mm)
    rec, truth = recorded
    tr = replay(PRM, rec, 0, len(rec.t) - 1, State.from_array(truth[0]), Phase.FLIGHT)
    np.testing.assert_allclose(tr.z, truth[:, 0], atol=1e-9)
    np.testing.assert_allclose(tr.p, truth[:, 2], atol=1e-9)
    late = replay(PRM, with_lag(rec, 1), 0, len(rec.t) - 1, State.from_array(truth[0]),
                  Phase.FLIGHT)
    assert np.max(np.abs(late.z - truth[:, 0])) > 1e-4


def test_the_batch_replay_is_the_single_run_replay_bit_for_bit(recorded):
    rec, _ = recorded
    segs = hop_segments(rec)
    starts = [local_state(rec, a, PRM) for a, _ in segs]
    batch = replay_many([PRM] * len(segs), rec, segs, starts)
    assert len(segs) >= 4
    for (a, b), x0, tr in zip(segs, starts, batch):
        ref = replay_stepwise(PRM, rec, a, b, x0)
        for k in ("z", "zdot", "p", "pdot", "phase", "tau"):
            assert np.array_equal(getattr(tr, k), getattr(ref, k)), k


def test_a_driver_run_replays_with_each_torque_from_the_time_it_was_written():
    run, truth = make_driver_run(PRM, 1.5)
    rec = from_run(run, "driver")
    assert rec.pieces_t is not None and torque_lag(rec, PRM, hop_segments(rec))[0] == 0
    tr = replay(PRM, rec, 0, len(rec.t) - 1, State.from_array(truth[0]), Phase.FLIGHT)
    np.testing.assert_allclose(tr.z, truth[:, 0], atol=1e-9)
    np.testing.assert_allclose(tr.p, truth[:, 2], atol=1e-9)
    # the samples' own convention (the torque they report over the period that ends there)
    # is 0.4 ms off at every switch
    blind = from_run(dataclasses.replace(run, applied=None), "driver")
    off = replay(PRM, blind, 0, len(rec.t) - 1, State.from_array(truth[0]), Phase.FLIGHT)
    assert np.max(np.abs(off.z - truth[:, 0])) > 1e-5


def test_a_bag_stamped_with_wall_clock_times_replays_on_its_own_clock():
    # a hardware bag's stamps are near 1.8e9 s, where a double resolves only 2.4e-7 s: a replay
    # run on them rounded its torque's pieces and its event times to that, and the trajectory
    # jumped by up to 0.3 um when a parameter moved by a few ppm (the fit's finite differences
    # then pointed nowhere). The recording counts time from its first sample instead
    run, truth = make_driver_run(PRM, 1.5, t0=1.8e9)
    rec = from_run(run, "driver")
    assert rec.t[0] == 0.0 and rec.t_origin == run.t[0]
    tr = replay(PRM, rec, 0, len(rec.t) - 1, State.from_array(truth[0]), Phase.FLIGHT)
    np.testing.assert_allclose(tr.z, truth[:, 0], atol=1e-9)
    np.testing.assert_allclose(tr.p, truth[:, 2], atol=1e-9)
    # smooth in the parameters: the replay moves in proportion to a small change of one
    x0 = State.from_array(truth[0])
    z = [replay(dataclasses.replace(PRM, F_z=PRM.F_z * (1 + e)), rec, 0, len(rec.t) - 1, x0,
                Phase.FLIGHT).z for e in (0.0, 2e-6, 4e-6)]
    d1, d2 = z[1] - z[0], z[2] - z[1]
    assert np.max(np.abs(d1)) > 1e-10
    assert np.max(np.abs(d2 - d1)) < 1e-2 * np.max(np.abs(d1)), (np.max(np.abs(d2 - d1)),
                                                               np.max(np.abs(d1)))


def test_the_lag_search_finds_no_lag_in_a_simulator_run(recorded):
    rec, _ = recorded
    lag, errs = input_lag(rec, PRM, hop_segments(rec))
    assert lag == 0 and errs[0] < errs[1] < errs[2] < errs[3], errs


def test_hop_segments_run_apex_to_apex_and_skip_lost_samples(recorded):
    rec, _ = recorded
    segs = hop_segments(rec)
    assert len(segs) >= 5 and segs[0][0] == 0
    for (a, b), (c, _d) in zip(segs, segs[1:]):
        assert b == c and np.any(rec.phase[a:b] == Phase.STANCE)
    a, b = segs[2]
    lost = dataclasses.replace(rec, gaps=np.array([a + 10]))
    assert (a, b) not in hop_segments(lost) and len(hop_segments(lost)) == len(segs) - 1


def test_local_state_estimates_velocity_from_quantised_positions(recorded):
    rec, truth = recorded
    for i in [int(a) + d for a in rec.apexes[:3] for d in (-40, 0, 40)]:  # in flight
        x = local_state(rec, i, PRM)
        assert abs(x.zdot - truth[i, 1]) < 2e-3 and abs(x.pdot - truth[i, 3]) < 2e-3, (i, x)


def test_compare_with_the_true_model_has_sub_millimetre_hop_errors(recorded, tmp_path):
    rec, _ = recorded
    res = compare(rec, PRM, tmp_path)
    per_hop = res["per_hop"]["errors"]
    assert len(per_hop) >= 4
    assert max(abs(e.apex_error) for e in per_hop) < 5e-4
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    assert (tmp_path / "hop_errors_per_hop.csv").read_text().count("\n") == len(per_hop) + 1
    wrong = compare(rec, HopperParams(), tmp_path / "default")  # Table 1 friction instead
    assert max(abs(e.apex_error) for e in wrong["per_hop"]["errors"]) > 2e-3


def test_the_run_replay_starts_from_the_first_samples(recorded):
    rec, truth = recorded
    tr = replay_run(rec, PRM)
    assert abs(tr.z[0] - truth[0, 0]) < 3e-5 and tr.t[0] == rec.t[0]
    hops = match(measured_hops(rec, PRM), model_hops(tr, PRM), PRM.l0)
    assert abs(hops[0].apex_error) < 1e-3  # the first hops agree before any drift


def test_a_run_without_stance_is_refused_with_the_reason():
    run, _ = make_run(PRM, 0.6, drop=3.0)
    with pytest.raises(ReplayError, match="no stance phases"):
        require_hops(from_run(run, "falling"), 1)


def test_a_run_too_short_to_fit_is_refused_with_the_reason():
    run, _ = make_run(PRM, 1.0)
    with pytest.raises(ReplayError, match=r"only \d complete apex-to-apex hop.*at least 3"):
        require_hops(from_run(run, "short"), 3)


def test_a_simulator_bag_is_replayed_without_lag_even_at_wrong_parameters(recorded):
    # at Table 1's friction a lag search would pick a false lag to absorb the model's error
    rec, _ = recorded
    assert torque_lag(rec, HopperParams(), hop_segments(rec)) == (0, {})
    hw = dataclasses.replace(rec, plant="hardware")
    assert torque_lag(hw, PRM, hop_segments(rec))[0] == 0  # searched, and none is best


def test_compare_labels_an_unactuated_run_after_figs_4_5(tmp_path):
    # a passive drop: the nut rests on its stop, no torque (the paper's unactuated validation)
    run, _ = make_run(PRM, 2.0, drop=0.80, taubar=0.0, kp=0.0, kd=0.0)
    res = compare(from_run(run, "passive"), PRM, tmp_path)
    assert res["actuated"] is False and res["lag"] == 0
    errs = res["per_hop"]["errors"]
    assert len(errs) >= 3 and max(abs(e.apex_error) for e in errs) < 5e-4
    assert max(abs(e.apex_error) for e in res["run"]["errors"]) < 5e-4  # no torque: no drift
