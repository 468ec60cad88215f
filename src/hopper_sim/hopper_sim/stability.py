"""Stability of the hopping limit cycle from the model: the touchdown-to-touchdown return map.

The section is touchdown (z = l0, falling). Its coordinates are ``w = (zdot, p, pdot)`` just
before touchdown: the paper's ``w_j = (zdot, pdot)`` plus the actuator length, which the
fourth-order model also carries from hop to hop. ``return_map(w)`` runs the exact simulator for
one hop. Newton's method on ``P(w) - w`` gives the fixed point, and the eigenvalues of the
map's Jacobian there are the cycle's nontrivial Floquet multipliers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hopper_sim._engine import EVENT_NAMES
from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams

if TYPE_CHECKING:
    from hopper_sim.batch import ModeCache

_TD, _LO, _APEX = (EVENT_NAMES.index(k) for k in ("touchdown", "liftoff", "apex"))


class NoCycleError(ModelError):
    """No hopping limit cycle was found (the hop dies out or Newton does not converge)."""


@dataclass
class CycleResult:
    fixed_point: np.ndarray     # (zdot [m/s], p [m], pdot [m/s]) just before touchdown
    multipliers: np.ndarray     # eigenvalues of the return map's Jacobian
    jacobian: np.ndarray
    apex_height: float          # m, z at the apex of the cycle
    residual: float             # |P(w*) - w*|
    iterations: int

    @property
    def stable(self) -> bool:
        return bool(np.max(np.abs(self.multipliers)) < 1.0)


class ReturnMap:
    """``P(w)``: one hop of the exact model under a torque law."""

    def __init__(self, params: HopperParams, law: TorqueLaw, max_hop_time: float = 3.0) -> None:
        self.params = params
        self.sim = HybridSimulator(params, law)
        self.max_hop_time = max_hop_time
        self.last_apex = float("nan")

    def __call__(self, w: np.ndarray) -> np.ndarray:
        zdot, p, pdot = (float(v) for v in w)
        if zdot >= 0:
            raise NoCycleError(f"touchdown velocity {zdot} m/s is not falling")
        sim = self.sim
        # the touchdown reset keeps (z, p) and all velocities; the toe's energy is lost
        sim.reset(State(self.params.l0, zdot, max(p, self.params.p_min), pdot), Phase.STANCE)
        lifted = False
        while sim.t < self.max_hop_time:
            for ev in sim.advance(0.05):
                if ev.kind == "liftoff":
                    lifted = True
                elif ev.kind == "apex" and lifted:
                    self.last_apex = ev.after.z
                elif ev.kind == "touchdown" and lifted:
                    x = ev.before
                    return np.array([x.zdot, x.p, x.pdot])
        raise NoCycleError("the hop did not come back to the ground (it died out or locked)")


def find_cycle(params: HopperParams, law: TorqueLaw, guess: np.ndarray, tol: float = 1e-10,
               max_iter: int = 30, step: float = 1e-6) -> CycleResult:
    """Newton on ``P(w) - w`` with a central-difference Jacobian."""
    pmap = ReturnMap(params, law)
    w = np.asarray(guess, dtype=float)
    for it in range(1, max_iter + 1):  # noqa: B007 (the count is returned)
        f = pmap(w) - w
        jac = _jacobian(pmap, w, step)
        dw = np.linalg.solve(jac - np.eye(3), -f)
        w = w + dw
        if np.max(np.abs(dw)) < tol:
            break
    else:
        raise NoCycleError(f"Newton did not converge in {max_iter} iterations (|dw| = "
                           f"{np.max(np.abs(dw)):.2e})")
    pw = pmap(w)
    apex = pmap.last_apex
    jac = _jacobian(pmap, w, step)
    return CycleResult(w, np.linalg.eigvals(jac), jac, apex, float(np.max(np.abs(pw - w))), it)


def _jacobian(pmap: ReturnMap, w: np.ndarray, step: float) -> np.ndarray:
    jac = np.empty((3, 3))
    for j in range(3):
        h = step * max(1.0, abs(w[j]))
        e = np.zeros(3)
        e[j] = h
        if j == 1 and w[1] - h < pmap.params.p_min:  # one-sided on the stop's side
            jac[:, j] = (pmap(w + e) - pmap(w)) / h
        else:
            jac[:, j] = (pmap(w + e) - pmap(w - e)) / (2 * h)
    return jac


def cycle_for_paper_law(params: HopperParams, taubar: float, kp: float, kd: float,
                        settle_hops: int = 60) -> CycleResult:
    """Settle by simulation from a drop, then polish the fixed point with Newton."""
    law = TorqueLaw.paper(params, taubar, kp, kd, p_ref=params.p_min)
    sim = HybridSimulator(params, law)
    sim.reset(State(params.l0 + 0.1, 0.0, params.p_min, 0.0))
    last = None
    while sim.t < 60.0 and sim.hops < settle_hops:
        for ev in sim.advance(0.1):
            if ev.kind == "touchdown":
                last = ev.before
    if last is None or sim.hops < settle_hops:
        raise NoCycleError(f"no steady hopping with taubar {taubar} Nm, kp {kp}, kd {kd}")
    return find_cycle(params, law, np.array([last.zdot, last.p, last.pdot]))


# -- many cycles at once, on the batch engine -------------------------------------------------

def return_maps(params: Sequence[HopperParams], laws: Sequence[TorqueLaw], ws: np.ndarray,
                max_hop_time: float = 3.0, modes: ModeCache | None = None
                ) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
    """:class:`ReturnMap` of every (params[i], laws[i]) at ``ws[i]``, in one batch whose runs
    end at their touchdown.

    Returns ``P(w)`` (n, 3), the apex height of each hop and, per set, None or why the map is
    undefined there (the messages of :class:`ReturnMap`)."""
    from hopper_sim.batch import simulate_batch  # batch imports hybrid, as this module does

    n = len(params)
    ws = np.asarray(ws, dtype=float).reshape(n, 3)
    out = np.full((n, 3), np.nan)
    apex = np.full(n, np.nan)
    errors: list[str | None] = [None] * n
    todo = []
    for i in range(n):
        if not ws[i, 0] < 0:
            errors[i] = f"touchdown velocity {float(ws[i, 0])} m/s is not falling"
        else:
            todo.append(i)
    lim = np.array([(params[i].l0, params[i].p_min) for i in todo]).reshape(-1, 2)
    x0 = np.column_stack([lim[:, 0], ws[todo, 0], np.maximum(ws[todo, 1], lim[:, 1]),
                          ws[todo, 2]])
    res = simulate_batch([params[i] for i in todo], [laws[i] for i in todo], x0, max_hop_time,
                         phases=[Phase.STANCE] * len(todo), strict=False, stop_hops=1,
                         modes=modes, ledger=False)
    for j, i in enumerate(todo):
        if res.errors[j] is not None:
            errors[i] = f"{res.errors[j]} in the hop from {ws[i].tolist()}"
            continue
        ev = res.events[j]  # the run ended at its first touchdown, if there was one
        kinds = ev[:, 1].tolist()  # a few events: a list is quicker than numpy here
        if kinds and kinds[-1] == _TD and _LO in kinds:
            out[i] = ev[-1, 8:11]  # zdot, p, pdot before the touchdown
            last = next((k for k in range(len(kinds) - 1, -1, -1) if kinds[k] == _APEX), -1)
            apex[i] = ev[last, 2] if last >= 0 else np.nan
        else:
            errors[i] = "the hop did not come back to the ground (it died out or locked)"
    return out, apex, errors


def find_cycles(params: Sequence[HopperParams], laws: Sequence[TorqueLaw], guesses: np.ndarray,
                tol: float = 1e-10, max_iter: int = 30, step: float = 1e-6,
                chord: np.ndarray | None = None, contraction: float = 0.05,
                modes: ModeCache | None = None) -> list[CycleResult | NoCycleError]:
    """:func:`find_cycle` for every set, the iterations of all sets in step: each round is one
    batch of the return maps at every unfinished set's point (with its central differences
    where a Jacobian is due). For a set with ``chord[i]`` (a guess close to the cycle) the
    Jacobian of a round is kept for the next steps while they shrink by ``contraction`` or
    better (a chord step costs one map instead of seven); otherwise, and always at the fixed
    point found, it is computed anew, so the multipliers are those of the Jacobian at the
    fixed point, as :func:`find_cycle` gives them. Without ``chord`` the steps are
    :func:`find_cycle`'s. A set without a cycle gets its :class:`NoCycleError` in the list."""
    n = len(params)
    w = np.asarray(guesses, dtype=float).reshape(n, 3).copy()
    its = np.zeros(n, dtype=int)
    converged = np.zeros(n, dtype=bool)
    jacs: list[np.ndarray | None] = [None] * n   # the Jacobian kept for chord steps
    last_dw = np.full(n, np.inf)
    keep = np.zeros(n, dtype=bool) if chord is None else np.asarray(chord, dtype=bool)
    results: list[CycleResult | NoCycleError | None] = [None] * n
    active = list(range(n))
    while active:
        sets: list[tuple[int, np.ndarray]] = []   # (set, point) in find_cycle's order of calls
        columns: dict[int, list[tuple[int, int, float]]] = {}  # (plus, minus or -1, h)
        ranges: dict[int, tuple[int, int]] = {}
        for i in active:
            k0 = len(sets)
            sets.append((i, w[i]))
            if converged[i] or jacs[i] is None:
                columns[i] = _columns(sets, i, w[i], step, params[i].p_min)
            ranges[i] = (k0, len(sets))
        idx = [s[0] for s in sets]
        pw, apex, errors = return_maps([params[i] for i in idx], [laws[i] for i in idx],
                                       np.array([s[1] for s in sets]), modes=modes)
        stepping: list[tuple[int, np.ndarray]] = []  # (set, f) of the sets taking a step
        for i in active:
            k0, k1 = ranges[i]
            failed = next((e for e in errors[k0:k1] if e is not None), None)
            if failed is not None:
                results[i] = NoCycleError(failed)
                continue
            f = pw[k0] - w[i]
            if i in columns:
                jac = np.empty((3, 3))
                for j, (plus, minus, h) in enumerate(columns[i]):
                    jac[:, j] = ((pw[plus] - pw[k0]) / h if minus < 0
                                 else (pw[plus] - pw[minus]) / (2 * h))
                jacs[i] = jac
            jac_i = jacs[i]
            assert jac_i is not None  # computed this round or kept from an earlier one
            if converged[i]:
                results[i] = CycleResult(w[i].copy(), np.linalg.eigvals(jac_i), jac_i,
                                         float(apex[k0]), float(np.max(np.abs(f))), int(its[i]))
                continue
            stepping.append((i, f))
        steps = _newton_steps([jacs[i] for i, _ in stepping], [f for _, f in stepping])
        still = []
        for (i, _), dw in zip(stepping, steps):
            its[i] += 1
            if dw is None:
                results[i] = NoCycleError("the return map's Jacobian minus the identity is "
                                          f"singular at {w[i].tolist()}")
                continue
            w[i] = w[i] + dw
            size = float(np.max(np.abs(dw)))
            if not keep[i] or (i not in columns and size > contraction * last_dw[i]):
                jacs[i] = None  # a Newton step next
            last_dw[i] = size
            if size < tol:
                converged[i] = True
            elif its[i] >= max_iter:
                results[i] = NoCycleError(f"Newton did not converge in {max_iter} iterations "
                                          f"(|dw| = {size:.2e})")
                continue
            still.append(i)
        active = still
    return [r for r in results if r is not None]


def _newton_steps(jacs: list, fs: list[np.ndarray]) -> list[np.ndarray | None]:
    """The Newton step dw of (J - I) dw = -f for every (J, f), in one stacked solve (each
    system solved as on its own); None where J - I is singular."""
    if not jacs:
        return []
    a = np.array(jacs) - np.eye(3)
    b = -np.array(fs)[:, :, None]
    try:
        return list(np.linalg.solve(a, b)[:, :, 0])
    except np.linalg.LinAlgError:  # one is singular: each on its own, to tell which
        out: list[np.ndarray | None] = []
        for ai, bi in zip(a, b):
            try:
                out.append(np.linalg.solve(ai, bi)[:, 0])
            except np.linalg.LinAlgError:
                out.append(None)
        return out


def _columns(sets: list[tuple[int, np.ndarray]], i: int, w: np.ndarray, step: float,
             p_min: float) -> list[tuple[int, int, float]]:
    """Append the central differences of :func:`_jacobian` at w to ``sets``; returns each
    column's (plus, minus or -1 for one-sided, step)."""
    cols = []
    for j in range(3):
        h = step * max(1.0, abs(w[j]))
        e = np.zeros(3)
        e[j] = h
        one_sided = j == 1 and w[1] - h < p_min  # one-sided on the stop's side
        sets.append((i, w + e))
        if not one_sided:
            sets.append((i, w - e))
        cols.append((len(sets) - (1 if one_sided else 2), -1 if one_sided else len(sets) - 1,
                     h))
    return cols


def cycles_for_paper_law(params: Sequence[HopperParams],
                         gains: Sequence[tuple[float, float, float]], settle_hops: int = 60,
                         guesses: np.ndarray | None = None,
                         modes: ModeCache | None = None) -> list[CycleResult | NoCycleError]:
    """:func:`cycle_for_paper_law` for every (params[i], (taubar, kp, kd) = gains[i]) in
    batches. ``guesses[i]`` (touchdown states (zdot, p, pdot) of hopping that has settled
    already, NaN where there is none) start Newton there instead of after a settling run of its
    own: it converges to the same cycle. ``modes`` keeps the modes built across the batches
    (:class:`hopper_sim.batch.ModeCache`)."""
    from hopper_sim.batch import simulate_batch

    n = len(params)
    laws = [TorqueLaw.paper(p, *g, p_ref=p.p_min) for p, g in zip(params, gains)]
    guesses = (np.full((n, 3), np.nan) if guesses is None
               else np.array(guesses, dtype=float).reshape(n, 3))
    failed: dict[int, NoCycleError] = {}
    given = np.all(np.isfinite(guesses), axis=1)
    todo = [i for i in range(n) if not given[i]]
    if todo:
        # the single search advances 0.1 s at a time while under 60 s and fewer than
        # settle_hops touchdowns: it can end at 60.1 s; its guess is the last touchdown
        res = simulate_batch([params[i] for i in todo], [laws[i] for i in todo],
                             [State(params[i].l0 + 0.1, 0.0, params[i].p_min, 0.0)
                              for i in todo], 60.1, strict=False, stop_hops=settle_hops,
                             modes=modes, ledger=False)
        for j, i in enumerate(todo):
            ev = res.events[j]
            td = ev[ev[:, 1] == EVENT_NAMES.index("touchdown")]
            if res.errors[j] is not None:
                failed[i] = NoCycleError(res.errors[j])
            elif len(td) >= settle_hops and td[settle_hops - 1, 0] < 60.0 + 0.1:
                guesses[i] = td[settle_hops - 1, 7:11][[1, 2, 3]]
            else:
                g = gains[i]
                failed[i] = NoCycleError(f"no steady hopping with taubar {g[0]} Nm, kp {g[1]}, "
                                         f"kd {g[2]}")
    ok = [i for i in range(n) if i not in failed]
    found = find_cycles([params[i] for i in ok], [laws[i] for i in ok], guesses[ok],
                        chord=given[ok], modes=modes)
    results: dict[int, CycleResult | NoCycleError] = {**failed, **dict(zip(ok, found))}
    return [results[i] for i in range(n)]
