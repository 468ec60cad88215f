"""The batch simulator against single runs advanced in uneven pieces (the engine restarted at
every call: its grid, mode selection and ledger carried over), on random parameter sets."""

import numpy as np
import pytest

from hopper_sim.batch import EVENT_NAMES, sample_batch, simulate_batch
from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams

MAIN = ("touchdown", "liftoff", "apex", "bottom", "stop", "lock")


def _random_sets(n: int, seed: int):
    rng = np.random.default_rng(seed)
    sets, laws, x0 = [], [], []
    for i in range(n):
        p = HopperParams(k=rng.uniform(3000, 5000), m_b=rng.uniform(7.6, 11.4),
                         F_p=rng.uniform(0, 8), F_z=rng.uniform(0, 3),
                         F_a=rng.choice([0.0, rng.uniform(0, 2)]), c=rng.uniform(2, 9))
        if i % 5 == 4:  # passive drops: sticking friction, the nut on its stop, coming to rest
            law = TorqueLaw.held()
        else:
            law = TorqueLaw.paper(p, rng.uniform(0.8, 1.7), rng.uniform(40, 160),
                                  rng.uniform(1, 4), p_ref=p.p_min)
        sets.append(p)
        laws.append(law)
        x0.append(State(rng.uniform(0.62, 0.8), 0.0, p.p_min, 0.0))
    return sets, laws, x0


def _single(p, law, x, duration, rng):
    """One run advanced in pieces of 0.1 ms to 0.7 s, as the plant node and the replay do."""
    sim = HybridSimulator(p, law)
    sim.reset(x)
    while sim.t < duration - 1e-12:
        sim.advance(min(float(rng.choice([1e-4, 1e-3, 7e-3, 0.05, 0.7])), duration - sim.t))
    return sim


def test_batch_matches_single_runs_advanced_in_pieces_to_1e_9():
    sets, laws, x0 = _random_sets(15, seed=7)
    duration = 6.0
    res = simulate_batch(sets, laws, x0, duration)
    kinds_seen = set()
    rng = np.random.default_rng(11)
    for i, (p, law, x) in enumerate(zip(sets, laws, x0)):
        sim = _single(p, law, x, duration, rng)
        assert len(res.events[i]) == len(sim.events), i
        kinds_seen |= {e.kind for e in sim.events}
        ref = [(e.t, e.kind, e.after) for e in sim.events if e.kind in MAIN]
        got = [r for r in res.events[i] if EVENT_NAMES[int(r[1])] in MAIN]
        assert [k for _, k, _ in ref] == [EVENT_NAMES[int(r[1])] for r in got], i
        for (t, kind, after), row in zip(ref, got):
            assert abs(row[0] - t) < 1e-9, (i, kind, t, row[0])
            np.testing.assert_allclose(row[2:6], np.array(after), rtol=0, atol=1e-9)
        np.testing.assert_allclose(res.final[i], np.array(sim.state), rtol=0, atol=1e-9)
        assert res.final_phase[i] == int(sim.phase) and res.hops[i] == sim.hops
        np.testing.assert_allclose(res.stance_work[i], sim.stance_motor_work, rtol=1e-9,
                                   atol=1e-9)
    # the sample exercised the hybrid structure, not only the hopping cycle
    assert {"touchdown", "liftoff", "apex", "bottom", "stop", "torque"} <= kinds_seen, kinds_seen
    assert kinds_seen & {"slip_z", "slip_p", "pdot_zero", "release"}, kinds_seen


def test_a_small_event_buffer_is_grown_with_the_same_result():
    sets, laws, x0 = _random_sets(3, seed=3)
    a = simulate_batch(sets, laws, x0, 3.0)
    b = simulate_batch(sets, laws, x0, 3.0, events_per_second=0.1)
    for i in range(3):
        np.testing.assert_array_equal(a.events[i], b.events[i])
    assert a.apexes(0).size > 0 and np.all(a.apexes(0) > sets[0].l0)


def test_bad_sets_are_refused_with_their_index():
    p = HopperParams()
    law = TorqueLaw.paper(p, 1.2, 80.0, 2.0)
    good = State(0.7, 0.0, 0.0, 0.0)
    with pytest.raises(ModelError, match="set 1: p = -0.01 m is below the nut"):
        simulate_batch([p, p], [law, law], [good, State(0.7, 0.0, -0.01, 0.0)], 1.0)
    with pytest.raises(ModelError, match="set 0: initial state"):
        simulate_batch([p], [law], [State(float("nan"), 0.0, 0.0, 0.0)], 1.0)
    with pytest.raises(ValueError, match="one entry per set"):
        simulate_batch([p, p], [law], [good], 1.0)
    res = simulate_batch([p], [law], [good], 0.0)
    assert res.final_phase[0] == Phase.FLIGHT and len(res.events[0]) == 0


def test_samples_come_back_in_the_sets_order_whatever_the_groups_order_and_nan_where_failed():
    """Sets of one robot and law run as a group: [A, B, A] runs as A, A, B, and the samples
    must still come back as set 0, 1, 2; a set the model refuses (strict=False) has NaN."""
    sets, laws, x0 = _random_sets(2, seed=5)
    a, b = (sets[0], laws[0], x0[0]), (sets[1], laws[1], x0[1])
    ends = np.array([[0.05, 0.1, 0.2]] * 3)
    alone = [sample_batch([p], [law], [x], ends[:1]).samples[0] for p, law, x in (a, b)]
    mixed = sample_batch([a[0], b[0], a[0]], [a[1], b[1], a[1]], [a[2], b[2], a[2]], ends)
    for i, ref in enumerate((alone[0], alone[1], alone[0])):
        np.testing.assert_array_equal(mixed.samples[i], ref)
    bad = State(a[2].z, 0.0, a[0].p_min - 0.01, 0.0)  # below the nut's stop
    some = sample_batch([a[0], b[0]], [a[1], b[1]], [bad, b[2]], ends[:2], strict=False)
    assert some.errors[0] is not None and some.errors[1] is None
    assert np.all(np.isnan(some.samples[0]))
    np.testing.assert_array_equal(some.samples[1], alone[1])


def test_per_hop_motor_energy_is_the_work_between_touchdown_and_liftoff():
    """simulate_paper's per-hop energy is the stance work between the touchdown and liftoff
    instants, as the batch kernel (an independent implementation) records it at each event.
    It used to read the ledger at the end of the advance call that held the touchdown, up to
    10 ms into the stance, and was off by up to 0.08 J (0.7 %) a hop."""
    from hopper_sim.law_config import LawConfig
    from hopper_sim.simulate import simulate_paper

    prm = HopperParams()
    for taubar in (0.9, 1.2, 1.5):
        g = LawConfig(taubar=taubar)
        rows, _ = simulate_paper(prm, g, 0.7, 6.0)
        law = TorqueLaw.paper(prm, g.taubar, g.kp, g.kd, p_ref=prm.p_min)
        ev = simulate_batch([prm], [law], [State(0.7, 0.0, prm.p_min, 0.0)], 6.0).events[0]
        td = ev[ev[:, 1] == EVENT_NAMES.index("touchdown")]
        lo = ev[ev[:, 1] == EVENT_NAMES.index("liftoff")]
        assert len(rows) >= 8
        for i, r in enumerate(rows):
            assert r.t_touchdown == pytest.approx(td[i, 0], abs=1e-9)
            assert r.motor_energy == pytest.approx(lo[i, 6] - td[i, 6], rel=1e-9, abs=1e-9)
            assert r.stance_duration == pytest.approx(lo[i, 0] - td[i, 0], abs=1e-9)


def test_a_released_cache_hands_its_emptied_stores_to_the_next_and_keeps_no_more_than_its_cap(
        monkeypatch):
    from hopper_sim import batch

    prm = HopperParams()
    other = prm.replace(k=prm.k * 1.3, F_p=prm.F_p * 2.0)  # the same mode keys, other modes
    law = TorqueLaw.paper(prm, 1.2, 80.0, 10.0, p_ref=prm.p_min)
    x0 = [State(0.7, 0.0, prm.p_min, 0.0)] * 2
    monkeypatch.setattr(batch, "_free", [])  # no list released by an earlier test
    # on a cache of its own that is never released: its stores go to no later cache
    expected = simulate_batch([other] * 2, [law] * 2, x0, 3.0, modes=batch.ModeCache())
    first = batch.ModeCache()  # fresh stores, filled with the first robot's modes
    simulate_batch([prm, prm], [law, law], x0, 3.0, modes=first)
    stores = first.stores
    first.release()
    second = batch.ModeCache()
    assert second.stores is stores and len(stores) >= 1  # reused, not allocated anew
    again = simulate_batch([other] * 2, [law] * 2, x0, 3.0, modes=second)
    for a, b in zip(expected.events, again.events):  # no mode of the first robot was left
        assert np.array_equal(a, b)
    second.release()
    batch._free.clear()
    monkeypatch.setattr(batch, "FREE_STORES", 2)
    third = batch.ModeCache()
    assert list(third.slots([(b"a", 0), (b"b", 0), (b"a", 0)])) == [0, 1, 0]
    assert len(third.stores) == 2
    assert list(third.slots([(b"c", 0)])) == [2] and len(third.stores) == 3  # grown
    third.release()
    assert batch._free == []  # past the cap: let go


def test_modes_kept_between_calls_and_a_stop_at_a_touchdown_change_nothing_else():
    from hopper_sim.batch import ModeCache

    prm = HopperParams()
    laws = [TorqueLaw.paper(prm, tb, 80.0, 10.0, p_ref=prm.p_min) for tb in (1.0, 1.2, 1.4)]
    x0 = [State(0.7, 0.0, prm.p_min, 0.0)] * 3
    fresh = simulate_batch([prm] * 3, laws, x0, 4.0)
    modes = ModeCache()
    for _ in range(2):  # the second call finds every mode built
        kept = simulate_batch([prm] * 3, laws, x0, 4.0, modes=modes)
        for a, b in zip(fresh.events, kept.events):
            assert np.array_equal(a, b)
    third = simulate_batch([prm] * 3, laws, x0, 4.0, stop_hops=3, modes=modes)
    for i in range(3):
        td = fresh.of_kind(i, "touchdown")
        assert third.hops[i] == 3 and np.array_equal(third.events[i][-1], td[2])
        assert np.array_equal(third.final[i], td[2, 2:6])  # it ended there


def test_grid_tables_grown_as_runs_reach_them_are_the_powers_and_sums_they_stand_for():
    """A mode is built with its first grid steps; a run that jumps further grows its tables.
    Every step built, in whatever chunks, is Phi^(k+1), the guards and their rates on it, and
    the running sum of the one-step energy forms."""
    from hopper_sim import _engine as kb
    from hopper_sim.batch import ModeCache

    prm = HopperParams()
    law = TorqueLaw.paper(prm, 1.2, 80.0, 10.0, p_ref=prm.p_min)
    modes = ModeCache()
    simulate_batch([prm], [law], [State(0.7, 0.0, prm.p_min, 0.0)], 3.0, modes=modes)
    st = kb.store_at(modes.stores, 0)
    count = int(st[13][0])
    built, w0, _, ga, _ = st[29]
    steps = built[:count]
    # modes left within a few steps keep their first ones; flight and stance grew theirs
    assert steps.min() == kb.FIRST_STEPS and steps.max() > 2 * kb.FIRST_STEPS
    assert np.all(steps <= kb.N_STEPS)
    for idx in range(count):
        n, k = int(st[3][idx]), int(steps[idx])
        P, C, G = st[9][idx][:k], st[10][idx][:k], st[2][idx, :n]
        power, total = np.empty((k, 6, 6)), np.empty((k, 6, 6))
        prev, acc = np.eye(6), np.zeros((6, 6))
        for j in range(k):  # Phi^(j+1), and the sum of the one-step forms over the first j+1
            power[j] = np.linalg.matrix_power(P[0], j + 1)
            acc = acc + prev.T @ w0[idx] @ prev
            total[j], prev = acc, P[j]
        assert np.allclose(P, power, rtol=1e-11, atol=1e-13), idx
        rows = st[14][idx, :k * n].reshape(k, n, 6)  # the guards on each step, one block a step
        assert np.allclose(rows, G @ P, rtol=1e-12, atol=1e-14), idx
        rates = st[15][idx, :k * n].reshape(k, n, 6)
        assert np.allclose(rates, ga[idx, :n] @ P, rtol=1e-12, atol=1e-14), idx
        assert np.allclose(C, total, rtol=1e-11, atol=1e-16), idx
    modes.release()
