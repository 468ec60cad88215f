"""Compiled inner loop of the exact simulator (numba): advance one mode to its first event.

Inputs are the per-mode tables built in :mod:`hopper_sim.hybrid` (powers of the step's matrix
exponential, guards and their rates on the grid, cumulative Van Loan ledger matrices, and the
exponential's Taylor series ``A^k / k!``). Between grid points an event is located on that series
by bisection to about 1e-15 s; a guard that turns back towards zero inside a step is checked at
its extremum (grazing), so a crossing and return between grid points is not missed.
:func:`hopper_sim._batch_kernel._advance` repeats this algorithm for the batch simulator: a fix
here belongs there too.
"""

from __future__ import annotations

import numpy as np
from numba import njit

NEAR_ZERO = 1e-12  # guard units
NEAR_T = 1e-10     # s


@njit(cache=True)
def _horner(c: np.ndarray, t: float) -> float:
    acc = 0.0
    for k in range(c.shape[0] - 1, -1, -1):
        acc = acc * t + c[k]
    return acc


@njit(cache=True)
def _dhorner(c: np.ndarray, t: float) -> float:
    acc = 0.0
    for k in range(c.shape[0] - 1, 0, -1):
        acc = acc * t + k * c[k]
    return acc


@njit(cache=True)
def _bisect(c: np.ndarray, deriv: bool, s0: float, hi: float) -> float:
    """Zero of the polynomial (or of its derivative) on (0, hi], the sign at 0 taken as s0."""
    lo = 0.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi or hi - lo <= 1e-15:
            break
        v = _dhorner(c, mid) if deriv else _horner(c, mid)
        if s0 * v > 0:
            lo = mid
        else:
            hi = mid
    return hi


@njit(cache=True)
def _start_sign(g0: float, d0: float, c2: float) -> float:
    """The side a guard starts on: its sign, or near zero that of its rate (or curvature)."""
    if abs(g0) <= NEAR_ZERO + NEAR_T * abs(d0):
        return np.sign(d0) if abs(d0) > 1e-12 else np.sign(c2)
    return np.sign(g0)


@njit(cache=True)
def _start_signs(g0: np.ndarray, d0: np.ndarray, c2: np.ndarray) -> np.ndarray:
    s = np.empty_like(g0)
    for i in range(g0.shape[0]):
        s[i] = _start_sign(g0[i], d0[i], c2[i])
    return s


@njit(cache=True)
def _gram2(V: np.ndarray, Qm: np.ndarray, Qd: np.ndarray, t: float) -> tuple[float, float]:
    """Integrals over [0, t] of y^T Q y for y(s) = sum_k s^k V[k], for the two Q's."""
    n = V.shape[0]
    w = np.empty(2 * n)
    tp = t
    for e in range(1, 2 * n + 1):
        w[e - 1] = tp / e
        tp *= t
    Mm = V @ Qm @ V.T
    Md = V @ Qd @ V.T
    a = 0.0
    b = 0.0
    for j in range(n):
        for l in range(n):
            a += Mm[j, l] * w[j + l]
            b += Md[j, l] * w[j + l]
    return a, b


@njit(cache=True)
def _poly(V: np.ndarray, t: float) -> np.ndarray:
    """y(t) = sum_k t^k V[k] (Horner, row-wise)."""
    y = np.zeros(V.shape[1])
    for k in range(V.shape[0] - 1, -1, -1):
        y = y * t + V[k]
    return y


@njit(cache=True)
def advance_mode(y0: np.ndarray, t0: float, t_end: float, h: float, P: np.ndarray,
                 GP: np.ndarray, GAP: np.ndarray, C: np.ndarray, S: np.ndarray, GS: np.ndarray,
                 Qm: np.ndarray, Qd: np.ndarray):
    """Advance from ``y0`` at ``t0`` towards ``t_end`` in one mode.

    Returns (event, t, y, motor_work, damping_loss, hits): ``event`` is False when ``t_end`` was
    reached; otherwise ``hits`` flags the guards that reached zero at ``t``.
    """
    n_steps = P.shape[0]
    ny = y0.shape[0]
    n_g = GP.shape[0] // n_steps
    order = S.shape[0] // ny
    y = y0.copy()
    t = t0
    work = 0.0
    damp = 0.0
    hits = np.zeros(n_g, dtype=np.bool_)
    while True:
        remaining = t_end - t
        if remaining <= 1e-15:
            return False, t_end, y, work, damp, hits
        m = min(int(remaining / h * (1.0 + 1e-12)), n_steps)
        coef = (GS @ y).reshape(order, n_g)
        s0 = _start_signs(coef[0], coef[1], 2.0 * coef[2] if order > 2 else coef[1] * 0.0)
        if m > 0:
            g = (GP[:m * n_g] @ y).reshape(m, n_g)
            d = (GAP[:m * n_g] @ y).reshape(m, n_g)
            k = m
            for j in range(m):
                bad = False
                for i in range(n_g):
                    if s0[i] == 0.0:  # identically zero in this mode (e.g. a tie held by a stop)
                        continue
                    dprev = coef[1, i] if j == 0 else d[j - 1, i]
                    if (s0[i] * g[j, i] <= 0.0 or abs(g[j, i]) <= NEAR_ZERO
                            or (s0[i] * dprev < 0.0 and s0[i] * d[j, i] > 0.0)):
                        bad = True
                if bad:
                    k = j
                    break
            if k > 0:
                Ck = C[k - 1]
                work += y @ (Ck[0] @ y)
                damp += y @ (Ck[1] @ y)
                y = P[k - 1] @ y
                t += k * h
                if k == m:
                    continue
                coef = (GS @ y).reshape(order, n_g)
                s0 = _start_signs(coef[0], coef[1], 2.0 * coef[2] if order > 2 else
                                  coef[1] * 0.0)
            step = h
        else:
            step = remaining
        # one step (or the remainder) on the exact series, with event location
        t_first = np.inf
        roots = np.full(n_g, np.inf)
        for i in range(n_g):
            c = coef[:, i]
            s = s0[i]
            if s == 0.0:
                continue
            g_end = _horner(c, step)
            if s * g_end <= 0.0:
                roots[i] = _bisect(c, False, s, step)
            else:
                d_start = c[1]
                d_end = _dhorner(c, step)
                if s * d_start < 0.0 and s * d_end > 0.0:  # turned back: check the extremum
                    t_star = _bisect(c, True, -s, step)
                    if s * _horner(c, t_star) <= 0.0:
                        roots[i] = _bisect(c, False, s, t_star)
            if roots[i] < t_first:
                t_first = roots[i]
        V = (S @ y).reshape(order, ny)
        t_piece = step if t_first == np.inf else t_first
        a, b = _gram2(V, Qm, Qd, t_piece)
        work += a
        damp += b
        y_new = _poly(V, t_piece)
        if t_first == np.inf:
            y = y_new
            t += step
            continue
        for i in range(n_g):
            hits[i] = roots[i] <= t_first + 1e-12
        return True, t + t_first, y_new, work, damp, hits
