from pathlib import Path

import numpy as np
import pytest
import yaml
from ident_synth import make_driver_run, make_run

from hopper_ident.identify import DEFAULT_FIT, IdentifyError, check_names, identify
from hopper_ident.replay import from_run
from hopper_ident.report import write_yaml
from hopper_sim.params import HopperParams, params_from_yaml

TRUE = HopperParams(F_p=3.5, F_z=2.5, F_a=1.0, c=8.0)  # none of them Table 1's


@pytest.fixture(scope="module")
def fit():
    run, _ = make_run(TRUE, 2.4)
    return identify(from_run(run, "synthetic"), HopperParams(), DEFAULT_FIT, workers=2,
                    max_hops=4)


def test_friction_and_damping_are_recovered_from_quantised_sensors(fit):
    for name in DEFAULT_FIT:
        truth, est = getattr(TRUE, name), fit.estimate[name]
        assert abs(est - truth) < 0.01 * truth, (name, est, truth)
        lo, hi = fit.ci95[name]
        assert lo < est < hi and hi - lo < 0.1 * truth
    assert fit.not_identifiable == {}
    # near the encoders' quantisation (25 um and 0.6 um steps: RMS 7.2 and 0.18 um)
    assert fit.rms_after[0] < 3e-5 and fit.rms_after[1] < 1e-6
    assert fit.rms_before[0] > 30 * fit.rms_after[0]
    assert fit.lag == 0
    assert fit.exhausted == 0  # both passes stopped on the solver's tolerances


def test_a_driver_bag_with_wall_clock_stamps_is_fitted_as_closely_as_one_from_zero():
    # a hardware bag is stamped near 1.8e9 s: replayed on those times the fit's residuals were
    # rough at the scale of its finite differences, and this exact driver-like run's fit
    # ended 2.4 % off with 2.5 um of residual, against under 0.01 % on the run stamped from 12 s
    run, _ = make_driver_run(TRUE, 6.0, t0=1.8e9)
    fit = identify(from_run(run, "driver"), HopperParams(), DEFAULT_FIT, max_hops=12)
    for name in DEFAULT_FIT:
        truth, est = getattr(TRUE, name), fit.estimate[name]
        assert abs(est - truth) < 1e-3 * truth, (name, est, truth)
    # what is left: the stamps' own rounding (2.4e-7 s) moving each position to its grid time
    assert fit.rms_after[0] < 3e-7, fit.rms_after


def test_a_fit_that_runs_out_of_evaluations_says_so(monkeypatch):
    import hopper_ident.identify as ident

    run, _ = make_run(TRUE, 2.4)
    monkeypatch.setattr(ident, "MAX_NFEV", 3)
    res = identify(from_run(run, "synthetic"), HopperParams(), ("F_p", "c"), max_hops=3,
                   starts=1)
    assert res.exhausted == 2


def test_the_identified_yaml_loads_as_a_configuration(fit, tmp_path):
    base = Path(__file__).resolve().parents[2] / "hopper_bringup" / "config" / "default.yaml"
    out = tmp_path / "identified.yaml"
    write_yaml(out, base, fit, "synthetic")
    loaded = params_from_yaml(out, "plant")
    for name in DEFAULT_FIT:
        assert loaded.as_dict()[name] == pytest.approx(fit.estimate[name], rel=1e-12)
    assert loaded.m_b == HopperParams().m_b
    data = yaml.safe_load(out.read_text())
    assert data["controller"]["ros__parameters"]["law"] == "paper"  # the rest is kept


def test_a_parameter_the_run_does_not_excite_is_reported_not_fitted(tmp_path):
    # unactuated: the nut rests on its stop the whole run, so its friction F_a never acts
    run, _ = make_run(TRUE, 2.5, drop=0.80, taubar=0.0, kp=0.0, kd=0.0)
    start = TRUE.replace(F_z=1.5, F_a=0.0)  # the others known: they would bend F_z otherwise
    res = identify(from_run(run, "passive"), start, ("F_z", "F_a"), workers=1, max_hops=3)
    assert "F_a" in res.not_identifiable and "F_z" not in res.not_identifiable
    assert abs(res.estimate["F_z"] - TRUE.F_z) < 0.05 * TRUE.F_z
    base = Path(__file__).resolve().parents[2] / "hopper_bringup" / "config" / "default.yaml"
    write_yaml(tmp_path / "p.yaml", base, res, "passive")
    assert params_from_yaml(tmp_path / "p.yaml").F_a == HopperParams().F_a  # left as it was
    assert "NOT IDENTIFIABLE" in (tmp_path / "p.yaml").read_text()


@pytest.mark.parametrize("names, message", [
    (["F_q"], "unknown parameter"), (["l0"], "cannot be fitted"), (["c", "c"], "each parameter"),
])
def test_bad_fit_requests_name_the_problem(names, message):
    with pytest.raises(IdentifyError, match=message):
        check_names(names)


def test_too_few_hops_requested_is_refused():
    run, _ = make_run(TRUE, 2.0)
    with pytest.raises(IdentifyError, match=r"--max-hops = 2: allowed range is \[3, inf\)"):
        identify(from_run(run, "synthetic"), HopperParams(), max_hops=2)


def test_the_batched_fit_gives_the_stepwise_fit_bit_for_bit():
    # every Jacobian of the batched fit is one batch of replays; the reference replays hop by
    # hop on the single-run simulator and lets scipy take the differences one by one
    run, _ = make_run(TRUE, 2.4)
    rec = from_run(run, "synthetic")
    batched = identify(rec, HopperParams(), ("F_p", "c"), max_hops=3)
    stepwise = identify(rec, HopperParams(), ("F_p", "c"), max_hops=3, stepwise=True,
                        workers=1)
    assert batched.estimate == stepwise.estimate
    assert (batched.x0 == stepwise.x0).all() and batched.evaluations == stepwise.evaluations


def test_other_starts_are_tried_only_where_they_replay_closer_than_the_fit():
    import numpy as np

    from hopper_ident.identify import _other_starts

    target = np.array([3.5, 2.5, 1.0, 8.0])
    theta0 = np.array([5.0, 1.5, 0.1, 5.5, 0.7, 0.0, 0.01, 0.0])  # 4 parameters, one hop

    def residuals(points):  # a bowl around the target, the hop's state ignored
        return [p[:4] - target for p in points]

    assert _other_starts(theta0, np.r_[target, theta0[4:]], [0.0] * 8, [np.inf] * 8, 4, 2,
                         residuals) == []
    stuck = np.r_[9.7, 0.3, 0.01, 5.4, theta0[4:]]  # a fit that ended far from the target
    found = _other_starts(theta0, stuck, [0.0] * 8, [np.inf] * 8, 4, 2, residuals)
    assert len(found) == 2
    d = [float(np.linalg.norm(p[:4] - target)) for p in found]
    assert d[0] <= d[1] < np.linalg.norm(stuck[:4] - target)
    assert all((p[4:] == theta0[4:]).all() for p in found)  # the hops' states as given
    # within the span: each parameter scaled by 1/4 to 4 (of 1 where it is near zero)
    assert all((p[:4] >= 0.25 * np.maximum(theta0[:4], 1.0) - 1e-12).all() and
               (p[:4] <= 4.0 * np.maximum(theta0[:4], 1.0) + 1e-12).all() for p in found)


def test_a_start_count_out_of_range_is_refused():
    run, _ = make_run(TRUE, 2.0)
    with pytest.raises(IdentifyError, match=r"--starts = 0: allowed range is \[1, 16\]"):
        identify(from_run(run, "synthetic"), HopperParams(), starts=0)


def test_the_correlation_time_counts_the_samples_that_share_an_error():
    import numpy as np

    from hopper_ident.identify import correlation_time

    rng = np.random.default_rng(0)
    segs = [(0, 4000), (4000, 8000)]
    white = rng.standard_normal(16000)
    assert 0.8 < correlation_time(white, segs) < 1.3
    # each error shared by 20 neighbouring samples (a moving average): about 20
    shared = np.convolve(rng.standard_normal(16000 + 19), np.ones(20) / 20, mode="valid")
    assert 15 < correlation_time(shared, segs) < 25
    # the larger channel's counts: z white, p shared
    mixed = np.concatenate([white[:4000], shared[:4000], white[4000:8000], shared[4000:8000]])
    assert 15 < correlation_time(mixed, segs) < 25


def test_the_fits_jacobian_is_scipys_sparse_difference_bit_for_bit():
    """Multiple shooting's pattern (2 shared columns, 3 blocks of 4 of unequal rows), with a
    component at zero and one against its bound: the grouped differences the fit takes are
    those least_squares would take with jac_sparsity, entry for entry."""
    import numpy as np
    from scipy.optimize._numdiff import approx_derivative
    from scipy.sparse import csr_matrix

    from hopper_ident.identify import DIFF_STEP, _Jacobian

    sizes = [5, 3, 7]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    rows = [(0, int(offsets[-1]))] * 2 + [(int(offsets[j]), int(offsets[j + 1]))
                                          for j in range(3) for _ in range(4)]
    grid = np.arange(int(offsets[-1]), dtype=float)

    def fun(x):
        out = np.empty(int(offsets[-1]))
        for j in range(3):
            a, b = offsets[j], offsets[j + 1]
            s = x[2 + 4 * j:6 + 4 * j]
            t = grid[a:b]
            out[a:b] = (np.sin(x[0] * t + s[0]) * s[1] + np.exp(-x[1] * t) * s[2] ** 2
                        + s[3] * t ** 2 * x[0])
        return out

    x = np.array([0.7, 1.3, 0.2, -0.4, 0.0, 2.0, 1.1, 0.5, -2.0, 3.0, 0.3, 0.9, 1.5, -1.2])
    lo = np.full(len(x), -np.inf)
    hi = np.full(len(x), np.inf)
    hi[9] = 3.0  # at its bound: the step goes the other way
    pattern = np.zeros((int(offsets[-1]), len(x)))
    for c, (a, b) in enumerate(rows):
        pattern[a:b, c] = 1.0
    jac = _Jacobian(fun, rows, lo, hi, lambda xs: [fun(p) for p in xs])
    assert len(jac.groups) == 2 + 4
    got = jac(x)
    want = approx_derivative(fun, x, method="2-point", rel_step=DIFF_STEP, bounds=(lo, hi),
                             sparsity=csr_matrix(pattern))
    assert np.array_equal(got.toarray(), want.toarray())
    stored = got.tocoo()
    assert sorted(zip(stored.row.tolist(), stored.col.tolist())) == sorted(
        map(tuple, np.argwhere(pattern != 0).tolist()))


@pytest.mark.parametrize("kind", ["simulator", "driver"])
def test_a_batch_of_residual_vectors_is_each_vector_replayed_hop_by_hop(kind):
    # the batch gathers every residual from the engine's samples at once: each vector must be
    # the one its hops' own replays give, bit for bit, also where a model is invalid (every
    # residual MISS) or one hop's start is refused (that hop's MISS, the others replayed);
    # the driver's recording replays in pieces between sample and write times
    from ident_synth import make_driver_run

    from hopper_ident.identify import MISS, Evaluator
    from hopper_ident.replay import local_state, require_hops

    run, _ = make_run(TRUE, 2.4) if kind == "simulator" else make_driver_run(TRUE, 2.4)
    rec = from_run(run, kind)
    segs = require_hops(rec, 3)[:3]
    ev = Evaluator(rec, HopperParams(), ("F_p", "c"), segs)
    good = np.concatenate([[3.5, 8.0]] + [np.array(local_state(rec, a, TRUE)) for a, _ in segs])
    other = good.copy()
    other[0] = 4.0
    other[2 + 4] += 1e-4      # hop 1's height
    refused = good.copy()
    refused[2 + 4 + 2] = HopperParams().p_min - 1e-3  # hop 1's nut below its stop
    invalid = good.copy()
    invalid[0] = -1.0         # a negative friction is no model
    thetas = [good, other, refused, invalid]
    batch = ev.residuals_many(thetas)
    n1, n2 = 2 * (segs[0][1] - segs[0][0]), 2 * (segs[1][1] - segs[1][0])
    for theta, r in zip(thetas, batch):
        assert np.array_equal(r, np.concatenate([ev.segment_residuals(theta, j)
                                                 for j in range(len(segs))]))
    assert np.all(batch[3] == MISS) and np.all(batch[2][n1:n1 + n2] == MISS)
    # the other hops of the refused vector are those of the vector it was made from
    assert np.array_equal(batch[2][:n1], batch[0][:n1])
    assert np.array_equal(batch[2][n1 + n2:], batch[0][n1 + n2:])
    assert not np.array_equal(batch[0], batch[1])
