"""Batch simulation: many parameter sets (and laws, and initial states) at once, exactly.

:func:`simulate_batch` runs what ``HybridSimulator(params, law).reset(x0); advance(duration)``
runs, for every set, on the same compiled engine (:mod:`hopper_sim._engine`), one set per
thread over the machine's cores. Only the energy ledger is reduced to the motor work done in
stance (the damping integral is left out). :func:`sample_batch` runs pieces with a held torque
each and samples the state at each piece's end: what ``set_input(u_k); advance(...)`` gives,
for the replay of recorded torques and for searches on a time grid.

Example
-------
>>> from hopper_sim.params import HopperParams
>>> from hopper_sim.hybrid import TorqueLaw
>>> from hopper_sim.model import State
>>> sets = [HopperParams(k=k) for k in (3500.0, 4000.0)]
>>> laws = [TorqueLaw.paper(p, 1.2, 80.0, 2.0) for p in sets]
>>> res = simulate_batch(sets, laws, [State(0.7, 0.0, 0.0, 0.0)] * 2, 10.0)
>>> res.apexes(0)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np

from hopper_sim import _engine as kb
from hopper_sim.hybrid import HybridSimulator, TorqueLaw, initial_phase, law_array, param_vector
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams

EVENT_NAMES = kb.EVENT_NAMES


@dataclass(frozen=True)
class BatchResult:
    """Per set i: ``events[i]`` rows ``t, kind, z, zdot, p, pdot, stance_motor_work`` (the state
    after each event; kind indexes :data:`EVENT_NAMES`), then the state before it; the final
    state and phase, the motor work done in stance [J] and the touchdowns counted. ``errors[i]``
    is None for a run that went through, else what stopped it (only without ``strict``).
    ``samples[i, k]`` (of :func:`sample_batch`): z, zdot, p, pdot, phase and applied torque at
    the end of piece k."""

    events: list[np.ndarray]
    final: np.ndarray          # (n, 4) z, zdot, p, pdot at the end
    final_phase: np.ndarray    # (n,) Phase values
    stance_work: np.ndarray    # (n,) J
    hops: np.ndarray           # (n,)
    errors: list[str | None] = field(default_factory=list)
    samples: np.ndarray | None = None

    def of_kind(self, i: int, kind: str) -> np.ndarray:
        """Rows of set i's events of one kind (e.g. ``"apex"``)."""
        ev = self.events[i]
        return ev[ev[:, 1] == EVENT_NAMES.index(kind)]

    def apexes(self, i: int) -> np.ndarray:
        """Apex heights z [m] of set i, in order."""
        return self.of_kind(i, "apex")[:, 2]


def use_cores(n: int | None) -> None:
    """Run the engine's batches on ``n`` threads (None: all the cores numba found)."""
    if n is not None:
        most = int(getattr(numba.config, "NUMBA_NUM_THREADS", 1))
        numba.set_num_threads(max(1, min(n, most)))


FREE_STORES = 256  # emptied stores kept for reuse, in their caches' lists (each: about 1.7 MB
#                   touched); a list that would take the count past it is let go
_free: list[tuple[Any, int]] = []  # (typed list, stores it holds)


class ModeCache:
    """The engine's stores of built modes, kept from one batch call to the next: a stage of a
    search that runs the same robots and laws again (a sweep's cycle search, its return-time
    search) then builds no mode twice. One store per (robot and law, part) slot.

    :meth:`release` empties the stores and hands them, in their typed list, to the next cache
    made: a store is about 10 MB of address space, of which the modes built touch a few MB.
    Allocating them anew for every chunk of a long sweep let the C heap grow (the freed blocks
    were not given back to the system), and a new typed list costs numba's typing of the
    store's tuple on every store appended (about 0.3 ms each: most of a short replay). The list
    is made, grown and emptied by the engine's compiled functions (:func:`_engine.new_stores`):
    its methods called from Python were compiled anew in every process."""

    def __init__(self) -> None:
        self._slots: dict[tuple[bytes, int], int] = {}
        # the engine's typed list (made on the first slot) and how many stores it holds;
        # entries past the slots in use are emptied stores to reuse
        self.stores: Any = None
        self._held = 0
        if _free:
            self.stores, self._held = _free.pop()

    def __len__(self) -> int:
        return len(self._slots)

    def slots(self, keys: list[tuple[bytes, int]]) -> np.ndarray:
        """The stores' indices for these slots (new stores where not built yet)."""
        out = np.empty(len(keys), dtype=np.int64)
        for j, k in enumerate(keys):
            i = self._slots.get(k)
            if i is None:
                i = self._slots[k] = len(self._slots)
            out[j] = i
        need = len(self._slots)
        if self.stores is None:
            self.stores, self._held = kb.new_stores(need), max(need, 1)  # one at least
        elif need > self._held:
            kb.grow_stores(self.stores, need)
            self._held = need
        return out

    def release(self) -> None:
        """Empty the stores and keep them for reuse; the cache is empty afterwards."""
        if self.stores is not None:
            kb.empty_stores(self.stores, len(self._slots))
            if sum(held for _, held in _free) + self._held <= FREE_STORES:
                _free.append((self.stores, self._held))
        self._slots.clear()
        self.stores, self._held = None, 0


def simulate_batch(params: Sequence[HopperParams], laws: Sequence[TorqueLaw],
                   x0: Sequence[State] | np.ndarray, duration: float | np.ndarray,
                   events_per_second: float = 40.0, phases: Sequence[Phase | None] | None = None,
                   strict: bool = True, stop_hops: int = 0,
                   modes: ModeCache | None = None, ledger: bool = True) -> BatchResult:
    """Simulate every (params[i], laws[i], x0[i]) for ``duration`` seconds [s] (one for all,
    or one per set), in ``phases[i]`` (default: flight above l0, stance at or below).

    Raises ModelError, naming the set, for an invalid initial state or a run the model refuses
    (an event storm, a mode too stiff for the grid), as the single-run simulator would; without
    ``strict`` such a set's ``errors[i]`` says it instead. With ``stop_hops`` > 0 a run ends
    at its touchdown of that number (its final state is the state there). ``modes`` keeps the
    modes built for the next call with the same robots and laws. Without ``ledger`` the motor
    work is not integrated (the stance work is zero; states and events are the same).
    """
    n = len(params)
    spans = np.broadcast_to(np.asarray(duration, dtype=float), (n,)).reshape(n, 1)
    if not np.all((spans >= 0.0) & np.isfinite(spans)):
        raise ModelError(f"cannot advance by {duration} s")
    return _run(params, laws, x0, np.zeros(n), np.zeros((n, 1)), spans.copy(), False,
                events_per_second, phases, strict, stop_hops, modes, ledger)


def sample_batch(params: Sequence[HopperParams], laws: Sequence[TorqueLaw],
                 x0: Sequence[State] | np.ndarray, ends: np.ndarray,
                 inputs: np.ndarray | None = None,
                 t0: np.ndarray | None = None, phases: Sequence[Phase | None] | None = None,
                 reselect: bool = False, events_per_second: float = 40.0,
                 strict: bool = True, modes: ModeCache | None = None,
                 ledger: bool = True) -> BatchResult:
    """Every set i from ``x0[i]`` at ``t0[i]`` (default 0) through pieces k: the held torque
    ``inputs[i, k]`` [Nm] (for :meth:`TorqueLaw.held`; default 0) up to the time ``ends[i, k]``
    [s]; the state at each piece's end is in ``samples``. ``reselect`` selects the mode anew at
    every piece, as :meth:`HybridSimulator.set_input` does (a replay of recorded torques)."""
    n = len(params)
    ends = np.asarray(ends, dtype=float).reshape(n, -1)
    if not np.all(np.isfinite(ends)):
        raise ModelError("the pieces' end times must be finite")
    inputs = (np.zeros_like(ends) if inputs is None
              else np.asarray(inputs, dtype=float).reshape(ends.shape))
    if not np.all(np.isfinite(inputs)):
        raise ModelError("a held torque input is not finite")
    t0 = np.zeros(n) if t0 is None else np.asarray(t0, dtype=float).reshape(n)
    return _run(params, laws, x0, t0, inputs, ends, reselect, events_per_second, phases, strict,
                0, modes, ledger)


def _run(params: Sequence[HopperParams], laws: Sequence[TorqueLaw],
         x0: Sequence[State] | np.ndarray,
         t0: np.ndarray, inputs: np.ndarray, ends: np.ndarray, reselect: bool,
         events_per_second: float, phases: Sequence[Phase | None] | None,
         strict: bool, stop_hops: int, modes: ModeCache | None,
         ledger: bool = True) -> BatchResult:
    n = len(params)
    phases = [None] * n if phases is None else list(phases)
    if not (len(laws) == n and len(x0) == n and len(phases) == n):
        raise ValueError(f"params, laws, x0 and phases must have one entry per set: {n}, "
                         f"{len(laws)}, {len(x0)}, {len(phases)}")
    # sets often share one robot and one law: the engine rows and the mode key (the rows'
    # bytes) of each distinct pair of objects are made once, and equal keys get one code
    pairs: dict[tuple[int, int], int] = {}
    codes: dict[bytes, int] = {}
    pair_code = np.empty(n, dtype=np.int64)
    prm_rows: list[np.ndarray] = []  # per pair
    law_rows: list[np.ndarray] = []
    key_code: list[int] = []
    key_bytes: list[bytes] = []  # per code
    for i in range(n):
        pk = (id(params[i]), id(laws[i]))
        c = pairs.get(pk)
        if c is None:
            c = pairs[pk] = len(prm_rows)
            pr, la = param_vector(params[i]), law_array(laws[i])
            key = np.concatenate([pr, la.reshape(12)]).tobytes()
            kc = codes.get(key)
            if kc is None:
                kc = codes[key] = len(key_bytes)
                key_bytes.append(key)
            key_code.append(kc)
            prm_rows.append(pr)
            law_rows.append(la)
        pair_code[i] = c
    prms = np.asarray(prm_rows, dtype=float).reshape(-1, len(kb.PARAM_NAMES))[pair_code]
    law_arr = np.asarray(law_rows, dtype=float).reshape(-1, 2, 6)[pair_code]
    set_key = np.asarray(key_code, dtype=np.int64)[pair_code]
    x = np.array(x0, dtype=float).reshape(n, 4)
    y0 = np.zeros((n, 6))
    y0[:, :4] = x
    y0[:, 4] = 1.0
    y0[:, 5] = inputs[:, 0]
    # the single run's checks (initial_phase), for all sets at once; a set that fails one is
    # checked again by initial_phase itself, for its message
    l0, p_min = prms[:, kb.L0], prms[:, kb.PMIN]
    given = np.array([-1 if f is None else int(f) for f in phases], dtype=np.int64)
    ph0 = np.where(given >= 0, given,
                   np.where(x[:, 0] > l0, int(Phase.FLIGHT), int(Phase.STANCE))).astype(np.int64)
    fine = (np.all(np.isfinite(x), axis=1) & (x[:, 2] >= p_min)
            & ~((ph0 == int(Phase.FLIGHT)) & (x[:, 0] < l0))
            & ~((ph0 == int(Phase.STANCE)) & (x[:, 0] > l0)))
    errors: list[str | None] = [None] * n
    for i in np.flatnonzero(~fine).tolist():
        try:
            ph0[i] = int(initial_phase(State(*x[i].tolist()), params[i], phases[i]))
        except ModelError as exc:
            if strict:
                raise ModelError(f"set {i}: {exc}") from exc
            errors[i] = str(exc)
    span = float(np.max(ends[:, -1] - t0, initial=0.0)) if n else 0.0
    cap = int(events_per_second * max(span, 0.0)) + 64
    todo = np.array([i for i in range(n) if errors[i] is None], dtype=np.int64)
    events: list[np.ndarray] = [np.empty((0, kb.EV_COLS))] * n
    final = np.zeros((n, 4))
    final_phase = np.zeros(n, dtype=np.int64)
    work = np.zeros(n)
    hops = np.zeros(n, dtype=np.int64)
    samples = np.full((n, ends.shape[1], 6), np.nan)
    cache = modes if modes is not None else ModeCache()
    while len(todo):
        m = len(todo)
        ev = np.zeros((m, cap, kb.EV_COLS))
        n_ev = np.zeros(m, dtype=np.int64)
        status = np.zeros(m, dtype=np.int64)
        y_end = np.zeros((m, 6))
        ph_end = np.zeros(m, dtype=np.int64)
        w = np.zeros(m)
        hp = np.zeros(m, dtype=np.int64)
        smp = np.zeros((m, ends.shape[1], 6))
        # sets of one robot and law share the modes built: the engine runs them as a group
        # of at most a share of the sets, so that one robot's many runs use every core; a
        # robot and law split over several groups has a store (a part) for each
        order = np.argsort(set_key[todo], kind="stable")
        rows = todo[order]
        sk = set_key[rows]
        most = max(1, -(-m // (2 * numba.get_num_threads())))
        new_key = np.ones(m, dtype=bool)
        new_key[1:] = sk[1:] != sk[:-1]
        at = np.arange(m)
        pos = at - np.maximum.accumulate(np.where(new_key, at, 0))  # place in its key's run
        firsts = np.flatnonzero(new_key | (pos % most == 0))
        group_keys = [(key_bytes[k], p) for k, p in zip(sk[firsts].tolist(),
                                                         (pos[firsts] // most).tolist())]
        slots = cache.slots(group_keys)
        kb.run_batch(cache.stores, slots, prms[rows[firsts]], law_arr[rows[firsts]],
                     np.append(firsts, m), y0[rows], ph0[rows], t0[rows], inputs[rows],
                     ends[rows], reselect, HybridSimulator.max_step, ev, n_ev, status, y_end,
                     ph_end, w, hp, smp, stop_hops, ledger)
        todo = rows
        for j in np.flatnonzero((status != 0) & (status != 4)).tolist():
            if strict:
                raise ModelError(f"set {todo[j]}: {kb.STATUS[status[j]]}")
            errors[todo[j]] = kb.STATUS[status[j]]
        done = status == 0
        ok = todo[done]
        final[ok], final_phase[ok], samples[ok] = y_end[done, :4], ph_end[done], smp[done]
        work[ok], hops[ok] = w[done], hp[done]
        for j, i in zip(np.flatnonzero(done).tolist(), ok.tolist()):
            events[i] = ev[j, :n_ev[j]].copy()
        todo = todo[status == 4]  # the event buffer was too small: again with a larger one
        cap *= 4
    if modes is None:
        cache.release()
    return BatchResult(events, final, final_phase, work, hops, errors, samples)


def warm_up() -> None:
    """Compile the engine's batch entry into numba's cache beside the installed module (the
    set-up does it after a build, so that a first sweep, replay or fit does not)."""
    prm = HopperParams()
    sample_batch([prm], [TorqueLaw.held()], [State(0.7, 0.0, prm.p_min, 0.0)],
                 np.array([[0.001, 0.002]]), np.array([[0.5, 0.4]]), reselect=True)
    stores = kb.new_stores(1)
    kb.grow_stores(stores, 2)  # a cache that needs more stores than it made
    kb.store_at(stores, 1)


__all__ = ["BatchResult", "EVENT_NAMES", "ModeCache", "param_vector", "sample_batch",
           "simulate_batch", "use_cores", "warm_up"]
