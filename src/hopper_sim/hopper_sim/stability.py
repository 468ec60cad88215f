"""Stability of the hopping limit cycle from the model: the touchdown-to-touchdown return map.

The section is touchdown (z = l0, falling). Its coordinates are ``w = (zdot, p, pdot)`` just
before touchdown: the paper's ``w_j = (zdot, pdot)`` plus the actuator length, which the
fourth-order model also carries from hop to hop. ``return_map(w)`` runs the exact simulator for
one hop. Newton's method on ``P(w) - w`` gives the fixed point, and the eigenvalues of the
map's Jacobian there are the cycle's nontrivial Floquet multipliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams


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
