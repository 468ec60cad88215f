"""Batch simulation: many parameter sets (and laws, and initial states) at once, exactly.

:func:`simulate_batch` runs what ``HybridSimulator(params, law).reset(x0); advance(duration)``
runs, for every set, on the same compiled engine (:mod:`hopper_sim._engine`), one set per
thread over the machine's cores. Only the energy ledger is reduced to the motor work done in
stance (the damping integral is left out).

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
from dataclasses import dataclass

import numpy as np

from hopper_sim import _engine as kb
from hopper_sim.hybrid import HybridSimulator, TorqueLaw, initial_phase, law_array, param_vector
from hopper_sim.model import ModelError, State
from hopper_sim.params import HopperParams

EVENT_NAMES = kb.EVENT_NAMES


@dataclass(frozen=True)
class BatchResult:
    """Per set i: ``events[i]`` rows ``t, kind, z, zdot, p, pdot, stance_motor_work`` (the state
    after each event; kind indexes :data:`EVENT_NAMES`), then the state before it; the final
    state and phase, the motor work done in stance [J] and the touchdowns counted."""

    events: list[np.ndarray]
    final: np.ndarray          # (n, 4) z, zdot, p, pdot at the end
    final_phase: np.ndarray    # (n,) Phase values
    stance_work: np.ndarray    # (n,) J
    hops: np.ndarray           # (n,)

    def of_kind(self, i: int, kind: str) -> np.ndarray:
        """Rows of set i's events of one kind (e.g. ``"apex"``)."""
        ev = self.events[i]
        return ev[ev[:, 1] == EVENT_NAMES.index(kind)]

    def apexes(self, i: int) -> np.ndarray:
        """Apex heights z [m] of set i, in order."""
        return self.of_kind(i, "apex")[:, 2]


def simulate_batch(params: Sequence[HopperParams], laws: Sequence[TorqueLaw],
                   x0: Sequence[State], duration: float,
                   events_per_second: float = 40.0) -> BatchResult:
    """Simulate every (params[i], laws[i], x0[i]) for ``duration`` seconds [s].

    Raises ModelError, naming the set, for an invalid initial state or a run the model refuses
    (an event storm, a mode too stiff for the grid), as the single-run simulator would.
    """
    n = len(params)
    if not (len(laws) == n and len(x0) == n):
        raise ValueError(f"params, laws and x0 must have one entry per set: {n}, {len(laws)}, "
                         f"{len(x0)}")
    if not (duration >= 0.0 and np.isfinite(duration)):
        raise ModelError(f"cannot advance by {duration} s")
    prms = np.array([param_vector(p) for p in params]).reshape(n, len(kb.PARAM_NAMES))
    law_arr = np.array([law_array(law) for law in laws]).reshape(n, 2, 6)
    y0 = np.zeros((n, 6))
    phases = np.zeros(n, dtype=np.int64)
    for i, (p, x) in enumerate(zip(params, x0)):
        try:
            phases[i] = int(initial_phase(State(*x), p))  # the single run's checks
        except ModelError as exc:
            raise ModelError(f"set {i}: {exc}") from exc
        y0[i, :4] = x
        y0[i, 4] = 1.0
    cap = int(events_per_second * duration) + 64
    todo = np.arange(n)
    events: list[np.ndarray] = [np.empty((0, kb.EV_COLS))] * n
    final = np.zeros((n, 4))
    final_phase = np.zeros(n, dtype=np.int64)
    work = np.zeros(n)
    hops = np.zeros(n, dtype=np.int64)
    while len(todo):
        m = len(todo)
        ev = np.zeros((m, cap, kb.EV_COLS))
        n_ev = np.zeros(m, dtype=np.int64)
        status = np.zeros(m, dtype=np.int64)
        y_end = np.zeros((m, 6))
        ph_end = np.zeros(m, dtype=np.int64)
        w = np.zeros(m)
        hp = np.zeros(m, dtype=np.int64)
        kb.run_batch(prms[todo], law_arr[todo], y0[todo], phases[todo], float(duration),
                     HybridSimulator.max_step, ev, n_ev, status, y_end, ph_end, w, hp)
        for j, i in enumerate(todo.tolist()):
            if status[j] not in (0, 4):
                raise ModelError(f"set {i}: {kb.STATUS[status[j]]}")
            if status[j] == 0:
                events[i] = ev[j, :n_ev[j]].copy()
                final[i], final_phase[i], work[i], hops[i] = y_end[j, :4], ph_end[j], w[j], hp[j]
        todo = todo[status == 4]  # the event buffer was too small: again with a larger one
        cap *= 4
    return BatchResult(events, final, final_phase, work, hops)


__all__ = ["BatchResult", "EVENT_NAMES", "param_vector", "simulate_batch"]
