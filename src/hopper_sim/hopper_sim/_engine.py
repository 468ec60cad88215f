"""The simulation engine (numba): exact event-driven integration of the hopper's
piecewise-affine hybrid dynamics, for one run (:class:`hopper_sim.hybrid.HybridSimulator`) and
for many at once (:func:`hopper_sim.batch.simulate_batch`, one run per thread).

Inside a *mode* (contact phase, the direction or sticking of each dry friction, the nut on its
end stop or not, the active piece of the eq. 3 torque limit) the augmented state
``y = [z, zdot, p, pdot, 1, u]`` obeys ``ydot = A y``. A mode is built on first use: A, its
guards (affine functions of y whose zero crossings end it), the transition matrix of the 0.01 s
grid step and its powers, the guards on the grid, the energy forms, and the exponential's
Taylor series ``A^k / k!`` to the order where it is exact to rounding on the grid step. The
inner loop jumps over runs of grid steps in which no guard comes near zero, then locates the
first crossing on the series (Newton's method kept inside its bracket, to 1e-15 s); a guard
that turns back towards zero inside a step is checked at its extremum (grazing). At an event
the reset maps of :mod:`hopper_sim.model` are applied and the next mode is selected (ties
resolved by looking ahead). The energy ledger integrates motor work and damping exactly over
each piece and books the losses of every impact.

Parameter vector layout: :data:`PARAM_NAMES`. Event rows (:data:`EV_COLS` columns): ``t, kind,
z, zdot, p, pdot`` (the state after the event), ``stance_motor_work``, then the state before
the event's reset maps. Ledger entries: :data:`LEDGER_NAMES`. Status codes: :data:`STATUS`.
Nothing here is called per event from Python.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit, prange
from numba.typed import List

PARAM_NAMES = ("k", "c", "g", "s0", "l0", "m_bn", "m_bnt", "m_n", "alpha", "eta", "r",
               "tau_hat", "omega_hat", "F_z_stance", "F_z_flight", "F_a", "p_min")
(K, CC, GG, S0, L0, MBN, MBNT, MN, ALPHA, ETA, R, TH, WH, FZS, FZF, FA, PMIN) = range(17)

# event kinds (rows of the output; hopper_sim.hybrid.Event.kind)
EVENT_NAMES = ("touchdown", "liftoff", "apex", "bottom", "stop", "lock", "pdot_zero", "torque",
               "slip_z", "slip_p", "release", "unlock")
EV_TD, EV_LO, EV_APEX, EV_BOTTOM, EV_STOP, EV_LOCK, EV_PDZ = range(7)
# guard kinds -> the event they report when they are not handled specially
G_CONTACT, G_UNLOCK, G_VELZ, G_SLIPZ, G_STOP, G_VELP, G_SLIPP, G_RELEASE, G_TORQUE = range(9)
_GUARD_EVENT = np.array([-1, 11, -1, 8, -1, -1, 9, 10, 7])

STATUS = ("ok", "event storm (Zeno)", "mode too stiff for the grid step", "too many modes",
          "event buffer full", "a mode to build")
# select's answer where a mode it must look at is not built yet, and the status with which
# run and run_pieces return then: build_pending builds it, and the same call goes on
NEED_MODE = -4
S_BUILD = 5
EV_COLS = 11
LEDGER_NAMES = ("motor_work", "screw_loss", "damping_loss", "friction_loss", "touchdown_loss",
                "liftoff_loss", "stop_loss", "lock_loss")
(L_MOTOR, L_SCREW, L_DAMP, L_FRICTION, L_TD, L_LO, L_STOP, L_LOCK) = range(8)
NEAR_ZERO = 1e-12  # guard units: below this a guard is at its zero
NEAR_T = 1e-10     # s: a guard this close in time to its zero is at its zero

NY = 6
Z, ZD, P, PD, ONE, U = range(6)
# loops may be vectorised (reassociated sums, fused multiply-adds); inf and NaN keep their
# meaning, which the event logic relies on
FAST = {"contract", "reassoc", "nsz", "arcp"}
# the integration's functions (from the batch's run_pieces and the single run's run down to
# the guards' series) are compiled without numba's reference counting (_nrt=False): they
# allocate nothing and hand no new array to counted code, and the atomic count updates on
# every array (and on every member of the store's tuple) passed per call and per view were
# most of a replay's time. What allocates (the store, a mode's build) keeps its counting
LEAN: dict[str, Any] = {"_nrt": False}  # numba's private flag (its typing stubs omit it)
STUCK, STOP, LOCK = 0, 2, 3
V_LOCK = 0.01
ZENO_LIMIT = 200
N_STEPS = 48          # grid steps per segment table
FIRST_STEPS = 4       # of them built with the mode; the rest as a run first reaches them
MAX_G = 12            # guards per mode
MAX_ORDER = 120       # Taylor terms
MAX_MODES = 48        # distinct modes one run may use (there are 160)
# the store's scratch vectors (rows of its MAX_G-wide array): the guards' start sides, their
# rates at the last grid point, their roots; two buffers of the state; the state at the end
# of a piece, before an event, its rate and a point just ahead; the unit vector along pdot
(W_S0, W_DPREV, W_ROOTS, W_YA, W_YB, W_YNEW, W_BEFORE, W_YDOT, W_YAHEAD, W_EPD) = range(10)
W_ROWS = 10


@njit(cache=True, **LEAN)
def _horner(c: np.ndarray, t: float) -> float:
    acc = 0.0
    for k in range(c.shape[0] - 1, -1, -1):
        acc = acc * t + c[k]
    return acc


@njit(cache=True, **LEAN)
def _dhorner(c: np.ndarray, t: float) -> float:
    acc = 0.0
    for k in range(c.shape[0] - 1, 0, -1):
        acc = acc * t + k * c[k]
    return acc


@njit(cache=True, **LEAN)
def _start_sign(g0: float, d0: float, c2: float) -> float:
    """The side a guard starts on: its sign, or near zero that of its rate (or curvature)."""
    if abs(g0) <= NEAR_ZERO + NEAR_T * abs(d0):
        return np.sign(d0) if abs(d0) > 1e-12 else np.sign(c2)
    return np.sign(g0)


@njit(cache=True, fastmath=FAST)
def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b by loops: for these small products a BLAS call costs more than the
    arithmetic."""
    out = np.empty((a.shape[0], b.shape[1]))
    _mm_into(a, b, out)
    return out


@njit(cache=True, fastmath=FAST, **LEAN)
def _mm_into(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = a @ b, in place (out must not overlap a or b)."""
    n, k = a.shape
    m = b.shape[1]
    for i in range(n):
        for j in range(m):
            out[i, j] = 0.0
        for l in range(k):
            ail = a[i, l]
            if ail != 0.0:
                for j in range(m):
                    out[i, j] += ail * b[l, j]


@njit(cache=True, **LEAN)
def _copy(dst: np.ndarray, src: np.ndarray, n: int) -> None:
    """dst[:n] = src[:n] by a loop (an array assignment needs numba's reference counting)."""
    for i in range(n):
        dst[i] = src[i]


@njit(cache=True, fastmath=FAST, **LEAN)
def _mv_into(a: np.ndarray, y: np.ndarray, rows: int, out: np.ndarray) -> None:
    """out[:rows] = a[:rows] @ y by loops (out must not overlap y)."""
    for i in range(rows):
        acc = 0.0
        for j in range(a.shape[1]):
            acc += a[i, j] * y[j]
        out[i] = acc


@njit(cache=True)
def _unit(i: int) -> np.ndarray:
    v = np.zeros(NY)
    v[i] = 1.0
    return v


@njit(cache=True)
def _piece_vec(prm: np.ndarray, law: np.ndarray, phase: int, piece: int) -> np.ndarray:
    """Commanded torque (piece 0) or one piece of the eq. 3 limits, as a row over y."""
    if piece == 0:
        return law[phase].copy()
    v = np.zeros(NY)
    th = prm[TH]
    if piece <= 2:
        v[ONE] = th
    else:
        v[ONE] = -th
    if piece == 2 or piece == 4:
        v[PD] = -th / (prm[WH] * prm[R])
    return v


@njit(cache=True, **LEAN)
def _friction(prm: np.ndarray, phase: int) -> tuple[float, float]:
    return (prm[FZS] if phase == 1 else prm[FZF]), prm[FA]


@njit(cache=True, **LEAN)
def _cz_index(cz: int) -> int:
    return 0 if cz == 0 else (1 if cz == 1 else (2 if cz == -1 else 3))


@njit(cache=True, **LEAN)
def _cp_index(cp: int) -> int:
    return 0 if cp == 0 else (1 if cp == 1 else (2 if cp == -1 else 3))


@njit(cache=True, **LEAN)
def _mode_key(phase: int, cz: int, cp: int, piece: int) -> int:
    """The store's slot of a mode (phase, z friction, p friction or stop, torque piece)."""
    return ((phase * 4 + _cz_index(cz)) * 4 + _cp_index(cp)) * 5 + piece


@njit(cache=True)
def new_store(damping: bool):
    """The modes one run has built, by index: slot[mode key] -> index (-1: not built); A,
    guards, their number and kinds, applied torque row, holding-force rows and whether they
    apply, grid powers P and cumulative motor-work forms, the series order, the key (phase,
    cz, cp, piece), the count; the guards on the grid, their rates, the series and the guards'
    series (rows beyond a mode's own are unused); the cumulative damping forms (built only
    ``damping``: the batch does without), the damping rate row, the friction coefficients the
    ledger books per metre, and the options ([damping]); then scratch space for the
    integration, so that it allocates nothing per event (a store serves one run at a time):
    the guards' series, the W_* vectors, the state's series, the motor-work integral's terms,
    the guards hit and the event kinds, the friction options; last, per mode, the transition
    matrices over the last two step lengths shorter than the grid step (their lengths, NaN
    where none, and which one goes next): a replay's pieces mostly have one length; and the
    key (phase, cz, cp, piece) of the mode :func:`select` asks to be built; then what builds
    a mode's grid tables beyond their first FIRST_STEPS steps when a run first needs them
    (:func:`_extend`): per mode the steps built, the one-step energy forms (motor work,
    damping) and the guards' rates G A, then the extension's scratch matrices."""
    m = MAX_MODES
    vec = np.zeros((W_ROWS, MAX_G))
    vec[W_EPD, PD] = 1.0
    return (np.full(160, -1, np.int64), np.zeros((m, NY, NY)), np.zeros((m, MAX_G, NY)),
            np.zeros(m, np.int64), np.zeros((m, MAX_G), np.int64), np.zeros((m, NY)),
            np.zeros((m, NY)), np.zeros((m, NY)), np.zeros((m, 2), np.bool_),
            np.empty((m, N_STEPS, NY, NY)), np.empty((m, N_STEPS, NY, NY)), np.zeros(m, np.int64),
            np.zeros((m, 4), np.int64), np.zeros(1, np.int64),
            np.empty((m, N_STEPS * MAX_G, NY)), np.empty((m, N_STEPS * MAX_G, NY)),
            np.empty((m, MAX_ORDER * NY, NY)), np.empty((m, MAX_ORDER * MAX_G, NY)),
            np.empty((m, N_STEPS, NY, NY)), np.zeros((m, NY)), np.zeros((m, 2)),
            np.array([1 if damping else 0], np.int64),
            np.empty((MAX_G, MAX_ORDER)), vec, np.empty((MAX_ORDER, NY)),
            np.empty((3, 2 * MAX_ORDER)), np.zeros((2, MAX_G), np.bool_),
            np.empty((2, 4), np.int64),
            (np.full((m, 2), np.nan), np.empty((m, 2, NY, NY)), np.zeros(m, np.int64),
             np.zeros(4, np.int64)),
            (np.zeros(m, np.int64), np.empty((m, NY, NY)), np.empty((m, NY, NY)),
             np.empty((m, MAX_G, NY)), np.empty((4, NY, NY))))


@njit(cache=True)
def new_stores(n: int):
    """A typed list of n (at least one) empty stores without damping, for the batch. The typed
    list's own methods called from Python are compiled anew in every process (about 6 s here),
    so the list is made, grown (:func:`grow_stores`) and emptied (:func:`empty_stores`) in
    compiled code, whose machine code numba caches."""
    out = List()
    out.append(new_store(False))
    for _ in range(n - 1):
        out.append(new_store(False))
    return out


@njit(cache=True)
def grow_stores(stores, n: int) -> None:
    """Append empty stores to ``stores`` until it holds n."""
    while len(stores) < n:
        stores.append(new_store(False))


@njit(cache=True)
def store_at(stores, i: int):
    """The store ``stores[i]`` (its arrays, not copies) for a look from Python: the typed
    list's own ``__getitem__`` called from Python is compiled anew in every process (about 5 s
    for the store's tuple), this function once, into numba's cache."""
    return stores[i]


@njit(cache=True)
def empty_stores(stores, n: int) -> None:
    """Mark the first n stores of ``stores`` empty: no mode built, none counted."""
    for i in range(n):
        st = stores[i]
        st[0][:] = -1
        st[13][0] = 0


@njit(cache=True)
def _slip_guards(G: np.ndarray, kinds: np.ndarray, n: int, hold: np.ndarray, mag: float,
                 kind: int) -> int:
    """A stuck coordinate slips when its holding force reaches -mag or +mag."""
    G[n] = hold
    G[n, ONE] -= mag
    G[n + 1] = hold
    G[n + 1, ONE] += mag
    kinds[n] = kind
    kinds[n + 1] = kind
    return n + 2


@njit(cache=True)
def _mode(st, prm: np.ndarray, law: np.ndarray, phase: int, cz: int, cp: int,
          piece: int, h: float) -> int:
    """Index of the mode (built on first use); -1 if the store is full, -2 if its series does
    not converge on the grid step."""
    (slot, A_, G_, NG, KIND, TAU, HZ, HP, HAS, PP, CC_, ORD, KEY, COUNT, GP_, GAP_, S_, GS_,
     CD_, DV, FR, OPT) = st[:22]
    key = _mode_key(phase, cz, cp, piece)
    if slot[key] >= 0:
        return slot[key]
    if COUNT[0] >= MAX_MODES:
        return -1
    idx = COUNT[0]
    tau = _piece_vec(prm, law, phase, piece)
    fz_mag, fp_mag = _friction(prm, phase)
    k, c, g = prm[K], prm[CC], prm[GG]
    eZ, eZD, eP, ePD, e1 = _unit(Z), _unit(ZD), _unit(P), _unit(PD), _unit(ONE)
    if phase == 1:
        f_s = k * prm[S0] * e1 - k * eZ + k * eP + c * (ePD - eZD)
        h_z = -prm[MBN] * g * e1 + f_s
        m_x = prm[MBN]
        damp_rate = ePD - eZD
    else:
        f_s = k * (prm[S0] - prm[L0]) * e1 + k * eP + c * ePD
        h_z = -prm[MBNT] * g * e1
        m_x = prm[MBNT]
        damp_rate = ePD
    h_p = prm[MN] * g * e1 + prm[ETA] / prm[R] * tau - f_s
    if cz == 1 or cz == -1:
        h_z = h_z - fz_mag * cz * e1
    if cp == 1 or cp == -1:
        h_p = h_p - fp_mag * cp * e1
    H = np.empty((2, NY))
    H[0] = h_z
    H[1] = h_p
    M = np.array([[m_x, -prm[MN]], [-prm[MN], prm[ALPHA]]])
    free_z = cz == 1 or cz == -1
    free_p = cp == 1 or cp == -1
    acc = np.zeros((2, NY))
    if free_z and free_p:
        acc = np.linalg.solve(M, H)
    elif free_z:
        acc[0] = H[0] / M[0, 0]
    elif free_p:
        acc[1] = H[1] / M[1, 1]
    hold = H - _mm(M, acc)
    A = np.zeros((NY, NY))
    if free_z:
        A[Z, ZD] = 1.0
    if free_p:
        A[P, PD] = 1.0
    A[ZD] = acc[0]
    A[PD] = acc[1]
    G = np.zeros((MAX_G, NY))
    kinds = np.zeros(MAX_G, np.int64)
    n = 0
    if cz != LOCK:
        G[n] = eZ - prm[L0] * e1
        kinds[n] = G_CONTACT
    else:
        G[n] = hold[0]
        kinds[n] = G_UNLOCK
    n += 1
    if free_z:
        G[n] = eZD
        kinds[n] = G_VELZ
        n += 1
    if cz == STUCK:
        n = _slip_guards(G, kinds, n, hold[0], fz_mag, G_SLIPZ)
    if free_p:
        G[n] = eP - prm[PMIN] * e1
        kinds[n] = G_STOP
        n += 1
        if fp_mag > 0:
            G[n] = ePD
            kinds[n] = G_VELP
            n += 1
    if cp == STUCK:
        n = _slip_guards(G, kinds, n, hold[1], fp_mag, G_SLIPP)
    if cp == STOP:
        G[n] = hold[1]
        kinds[n] = G_RELEASE
        n += 1
    for other in range(5):
        if other != piece:
            diff = tau - _piece_vec(prm, law, phase, other)
            if np.any(diff != 0.0):
                G[n] = diff
                kinds[n] = G_TORQUE
                n += 1
    # series A^k / k! to the order where it is exact to rounding on the grid step
    order = 0
    term = np.eye(NY)
    SS = np.empty((MAX_ORDER * NY, NY))
    SS[0:NY] = term
    for kk in range(1, MAX_ORDER):
        term = _mm(A, term) / kk
        SS[kk * NY:(kk + 1) * NY] = term
        rowmax = 0.0
        for i in range(NY):
            s = 0.0
            for j in range(NY):
                s += abs(term[i, j])
            rowmax = max(rowmax, s)
        if rowmax * h ** kk < 1e-18:
            order = kk + 1
            break
    if order == 0:
        return -2
    Gn = G[:n].copy()
    S = S_[idx, :order * NY]  # the tables are built in their place in the store
    S[:] = SS[:order * NY]
    GS = GS_[idx, :order * n]
    for kk in range(order):
        GS[kk * n:(kk + 1) * n] = _mm(Gn, S[kk * NY:(kk + 1) * NY].copy())
    # grid tables: Phi = exp(A h) from the series, and the energy forms over one step,
    # W = int_0^h Phi(s)^T Q Phi(s) ds, exact to rounding on h by the choice of order
    phi = np.zeros((NY, NY))
    for kk in range(order - 1, -1, -1):
        phi = phi * h + S[kk * NY:(kk + 1) * NY]
    W0 = _form(S, order, tau, _unit(PD), h) / prm[R]
    damping = OPT[0] == 1
    Wd = c * _form(S, order, damp_rate, damp_rate, h) if damping else W0
    BUILT, W0_, WD_, GA_, SCR = st[29]
    W0_[idx] = W0
    WD_[idx] = Wd
    GA_[idx, :n] = _mm(Gn, A)
    G_[idx] = G
    PP[idx, 0] = phi
    BUILT[idx] = 0
    _extend(PP[idx], GP_[idx], GAP_[idx], CC_[idx], CD_[idx], W0_[idx], WD_[idx], G_[idx],
            GA_[idx], n, damping, BUILT[idx:idx + 1], FIRST_STEPS, SCR)
    A_[idx] = A
    NG[idx] = n
    KIND[idx] = kinds
    TAU[idx] = tau
    HZ[idx] = hold[0]
    HP[idx] = hold[1]
    HAS[idx, 0] = not free_z
    HAS[idx, 1] = not free_p
    ORD[idx] = order
    KEY[idx, 0] = phase
    KEY[idx, 1] = cz
    KEY[idx, 2] = cp
    KEY[idx, 3] = piece
    DV[idx] = damp_rate
    st[28][0][idx, :] = np.nan  # no short-step transition kept yet
    FR[idx, 0] = fz_mag * cz if free_z else 0.0
    FR[idx, 1] = fp_mag * cp if free_p else 0.0
    slot[key] = idx
    COUNT[0] = idx + 1
    return idx


@njit(cache=True)
def _form(S: np.ndarray, order: int, u: np.ndarray, v: np.ndarray, h: float) -> np.ndarray:
    """The symmetric W with y0^T W y0 = int_0^h (u . y(s)) (v . y(s)) ds for
    y(s) = sum_k s^k S_k y0: W = sym(sum_jl a_j b_l^T h^(j+l+1) / (j+l+1)), a_j = S_j^T u,
    b_l = S_l^T v."""
    cw = np.empty(2 * order)
    hp = h
    for e_ in range(2 * order):
        cw[e_] = hp / (e_ + 1)
        hp *= h
    a = np.zeros((order, NY))
    b = np.zeros((order, NY))
    for j in range(order):
        for q in range(NY):
            sa = 0.0
            sb = 0.0
            for i in range(NY):
                sa += S[j * NY + i, q] * u[i]
                sb += S[j * NY + i, q] * v[i]
            a[j, q] = sa
            b[j, q] = sb
    M = np.zeros((NY, NY))
    for j in range(order):
        Bj = np.zeros(NY)
        for l in range(order):
            for q in range(NY):
                Bj[q] += cw[j + l] * b[l, q]
        for q in range(NY):
            for q2 in range(NY):
                M[q, q2] += a[j, q] * Bj[q2]
    return 0.5 * (M + M.T)


@njit(cache=True, fastmath=FAST, **LEAN)
def _extend(P: np.ndarray, GP: np.ndarray, GAP: np.ndarray, C: np.ndarray, CD: np.ndarray,
            W0: np.ndarray, Wd: np.ndarray, G: np.ndarray, GA: np.ndarray, n: int,
            damping: bool, built: np.ndarray, upto: int, scr: np.ndarray) -> None:
    """A mode's grid tables from step ``built[0]`` up to ``upto`` (exclusive), each step's
    from the one before, as they would be built all at once: the powers P[k] = Phi^(k+1)
    (P[0] = Phi is set), the guards on them G P[k] and their rates G A P[k], and the
    cumulative energy forms C[k] = sum_{j<=k} P[j-1]^T W P[j-1] (P[-1] = I). A mode is built
    with its first FIRST_STEPS; a run that jumps further extends them (most modes of a run
    are left within a few grid steps)."""
    prev_t, tmp, term2, eye = scr[0], scr[1], scr[2], scr[3]
    for i in range(NY):
        for j in range(NY):
            eye[i, j] = 1.0 if i == j else 0.0
    for kk in range(built[0], upto):
        if kk > 0:
            _mm_into(P[0], P[kk - 1], P[kk])
        power = P[kk]
        _mm_into(G[:n], power, GP[kk * n:(kk + 1) * n])
        _mm_into(GA[:n], power, GAP[kk * n:(kk + 1) * n])
        prev = P[kk - 1] if kk > 0 else eye
        for i in range(NY):
            for j in range(NY):
                prev_t[i, j] = prev[j, i]
        _mm_into(prev_t, W0, tmp)
        _mm_into(tmp, prev, term2)
        for i in range(NY):
            for j in range(NY):
                C[kk, i, j] = term2[i, j] if kk == 0 else C[kk - 1, i, j] + term2[i, j]
        if damping:
            _mm_into(prev_t, Wd, tmp)
            _mm_into(tmp, prev, term2)
            for i in range(NY):
                for j in range(NY):
                    CD[kk, i, j] = term2[i, j] if kk == 0 else CD[kk - 1, i, j] + term2[i, j]
    built[0] = upto


@njit(cache=True)
def pieces(prm: np.ndarray, law: np.ndarray) -> np.ndarray:
    """All torque pieces as rows: pv[phase, piece]."""
    pv = np.empty((2, 5, NY))
    for ph in range(2):
        for pc in range(5):
            pv[ph, pc] = _piece_vec(prm, law, ph, pc)
    return pv


@njit(cache=True, **LEAN)
def _dot6(a: np.ndarray, y: np.ndarray) -> float:
    return a[0] * y[0] + a[1] * y[1] + a[2] * y[2] + a[3] * y[3] + a[4] * y[4] + a[5] * y[5]


@njit(cache=True, **LEAN)
def _rowdot(M: np.ndarray, m: int, i: int, y: np.ndarray) -> float:
    """M[m, i] . y, summed in _mv's order (no view, no allocation)."""
    acc = 0.0
    for j in range(NY):
        acc += M[m, i, j] * y[j]
    return acc


@njit(cache=True, **LEAN)
def _applied(pv: np.ndarray, phase: int, y: np.ndarray) -> int:
    """Bit mask of the pieces (law, hi_flat, hi_slope, lo_flat, lo_slope) giving the applied
    torque at y."""
    law_v = _dot6(pv[phase, 0], y)
    hf = _dot6(pv[phase, 1], y)
    hs = _dot6(pv[phase, 2], y)
    lf = _dot6(pv[phase, 3], y)
    ls = _dot6(pv[phase, 4], y)
    hi = hf if hf < hs else hs
    lo = lf if lf > ls else ls
    applied = min(max(law_v, lo), hi)
    tol = 1e-12 * max(1.0, abs(applied))
    out = 1 if abs(law_v - applied) <= tol else 0
    if abs(hi - applied) <= tol:
        out |= (2 if abs(hf - applied) <= tol else 0) | (4 if abs(hs - applied) <= tol else 0)
    if abs(lo - applied) <= tol:
        out |= (8 if abs(lf - applied) <= tol else 0) | (16 if abs(ls - applied) <= tol else 0)
    return out


@njit(cache=True, **LEAN)
def _bits(mask: int) -> int:
    n = 0
    while mask:
        n += mask & 1
        mask >>= 1
    return n


@njit(cache=True, **LEAN)
def _consistent(A_: np.ndarray, HZ: np.ndarray, HP: np.ndarray, KEY: np.ndarray,
                prm: np.ndarray, pv: np.ndarray, m: int, y: np.ndarray, fz_mag: float,
                fp_mag: float, ydot: np.ndarray, ahead: np.ndarray) -> bool:
    """Whether mode m is the one at y (``ydot`` and ``ahead``: scratch)."""
    phase, cz, cp, piece = KEY[m, 0], KEY[m, 1], KEY[m, 2], KEY[m, 3]
    for i in range(NY):
        ydot[i] = _rowdot(A_, m, i, y)
    tol = 1e-9
    if cz == LOCK:
        if _dot6(HZ[m], y) < -tol:
            return False
    elif cz == STUCK:
        if abs(_dot6(HZ[m], y)) > fz_mag + tol:
            return False
    elif fz_mag > 0 and abs(y[ZD]) <= 1e-12 and ydot[ZD] * cz <= 0:
        return False
    if cp == STOP:
        if _dot6(HP[m], y) > tol:
            return False
    elif cp == STUCK:
        if abs(_dot6(HP[m], y)) > fp_mag + tol:
            return False
    elif abs(y[PD]) <= 1e-12 and (fp_mag > 0 or abs(y[P] - prm[PMIN]) <= 1e-12):
        if ydot[PD] * cp <= 0:
            return False
    if _bits(_applied(pv, phase, y)) == 1:
        return True
    for i in range(NY):
        ahead[i] = y[i] + 1e-6 * ydot[i]
    return (_applied(pv, phase, ahead) >> piece) & 1 == 1


@njit(cache=True)
def build_pending(st, prm: np.ndarray, law: np.ndarray, h: float) -> int:
    """Build the mode :func:`select` asked for (it returned NEED_MODE): 0, or -2 where its
    series does not converge on the grid step. A store that is full is emptied and filled
    anew (a long replay of recorded torques can visit more modes than it holds; the modes
    built again are the same)."""
    pend = st[28][3]
    m = _mode(st, prm, law, pend[0], pend[1], pend[2], pend[3], h)
    if m == -1:
        st[0][:] = -1   # no mode is built
        st[13][0] = 0   # none counted
        m = _mode(st, prm, law, pend[0], pend[1], pend[2], pend[3], h)
    return min(m, 0)


@njit(cache=True)
def select_built(st, prm: np.ndarray, law: np.ndarray, pv: np.ndarray, phase: int,
                 y: np.ndarray, h: float) -> int:
    """:func:`select`, building the modes it asks for; negative: a status (-2 too stiff)."""
    while True:
        m = select(st, prm, law, pv, phase, y, h)
        if m != NEED_MODE:
            return m
        built = build_pending(st, prm, law, h)
        if built < 0:
            return built


@njit(cache=True, **LEAN)
def select(st, prm: np.ndarray, law: np.ndarray, pv: np.ndarray, phase: int,
           y: np.ndarray, h: float) -> int:
    """The mode consistent at y (ties looked ahead), among those built: NEED_MODE where one
    to look at is not built yet (its key is left in the store for :func:`build_pending`,
    which allocates, and so cannot run here)."""
    slot, A_, HZ, HP, KEY = st[0], st[1], st[6], st[7], st[12]
    fz_mag, fp_mag = _friction(prm, phase)
    z, zd, p, pd = y[0], y[1], y[2], y[3]
    vtol = 1e-12
    cz_opts = st[27][0]  # scratch
    ncz = 0
    if phase == 1 and abs(z - prm[L0]) <= 1e-12 and zd == 0.0:
        cz_opts[0] = LOCK
        ncz = 1
    if fz_mag == 0:
        cz_opts[ncz] = 1
        ncz += 1
    elif abs(zd) > vtol:
        cz_opts[ncz] = 1 if zd > 0 else -1
        ncz += 1
    else:
        cz_opts[ncz] = STUCK
        cz_opts[ncz + 1] = 1
        cz_opts[ncz + 2] = -1
        ncz += 3
    cp_opts = st[27][1]
    if abs(p - prm[PMIN]) <= 1e-12 and pd <= vtol:
        cp_opts[0] = STOP
        cp_opts[1] = 1
        ncp = 2
    elif fp_mag == 0:
        cp_opts[0] = 1
        ncp = 1
    elif abs(pd) > vtol:
        cp_opts[0] = 1 if pd > 0 else -1
        ncp = 1
    else:
        cp_opts[0] = STUCK
        cp_opts[1] = 1
        cp_opts[2] = -1
        ncp = 3
    pieces = _applied(pv, phase, y)
    npieces = _bits(pieces)
    first = -3
    for a in range(ncz):
        for b in range(ncp):
            for pc in range(5):
                if not (pieces >> pc) & 1:
                    continue
                m = slot[_mode_key(phase, cz_opts[a], cp_opts[b], pc)]
                if m < 0:
                    pend = st[28][3]
                    pend[0] = phase
                    pend[1] = cz_opts[a]
                    pend[2] = cp_opts[b]
                    pend[3] = pc
                    return NEED_MODE
                if ncz == 1 and ncp == 1 and npieces == 1:
                    return m
                if first == -3:
                    first = m
                if _consistent(A_, HZ, HP, KEY, prm, pv, m, y, fz_mag, fp_mag,
                               st[23][W_YDOT, :NY], st[23][W_YAHEAD, :NY]):
                    return m
    return first


@njit(cache=True, **LEAN)
def _record(ev: np.ndarray, n: int, t: float, kind: int, y: np.ndarray, work: float,
            before: np.ndarray) -> int:
    if n < ev.shape[0]:
        ev[n, 0] = t
        ev[n, 1] = kind
        _copy(ev[n, 2:6], y, 4)
        ev[n, 6] = work
        _copy(ev[n, 7:11], before, 4)
    return n + 1


@njit(cache=True, **LEAN)
def _kinetic(prm: np.ndarray, y: np.ndarray, phase: int) -> float:
    """model.kinetic_energy over the kernel's parameters: J = (alpha - m_n) r^2."""
    m_x = (prm[MBN] if phase == 1 else prm[MBNT]) - prm[MN]
    zd, pd = y[ZD], y[PD]
    return 0.5 * ((prm[ALPHA] - prm[MN]) * pd * pd + m_x * zd * zd + prm[MN] * (zd - pd) ** 2)


@njit(cache=True, **LEAN)
def _handle(NG: np.ndarray, KIND: np.ndarray, KEY: np.ndarray, prm: np.ndarray, m: int,
            hits: np.ndarray, y: np.ndarray, phase: int, t: float, ev: np.ndarray, n_ev: int,
            work: float, led: np.ndarray, has: np.ndarray, before: np.ndarray
            ) -> tuple[int, int, int]:
    """The reset maps at an event (model.touchdown, liftoff, stop_impact, the Zeno lock), their
    losses booked in ``led``; returns (phase, n_ev, hops+). ``has`` (9) and ``before`` (NY)
    are scratch."""
    ng = NG[m]
    has[:] = False
    for i in range(ng):
        if hits[i]:
            has[KIND[m, i]] = True
    cp = KEY[m, 2]
    hop = 0
    _copy(before, y, NY)
    if has[G_CONTACT]:
        y[Z] = prm[L0]
        zd = y[ZD]
        if phase == 0 and zd < 0:
            led[L_TD] += 0.5 * (prm[MBNT] - prm[MBN]) * zd * zd
            phase = 1
            hop = 1
            n_ev = _record(ev, n_ev, t, EV_TD, y, work, before)
        elif phase == 1 and 0 < zd < V_LOCK:
            # hops of vanishing height: the body comes to rest on the leg stop
            e0 = _kinetic(prm, y, 1)
            pdot = 0.0 if cp == STOP else y[PD] - prm[MN] / prm[ALPHA] * zd
            y[ZD] = 0.0
            y[PD] = pdot
            led[L_LOCK] += e0 - _kinetic(prm, y, 1)
            n_ev = _record(ev, n_ev, t, EV_LOCK, y, work, before)
        elif phase == 1 and zd > 0:
            e0 = _kinetic(prm, y, 1)
            if cp == STOP:
                y[ZD] = prm[MBN] / prm[MBNT] * zd
                y[PD] = 0.0
            else:
                a = prm[ALPHA]
                ratio = (prm[MBN] - prm[MN] ** 2 / a) / (prm[MBNT] - prm[MN] ** 2 / a)
                znew = ratio * zd
                y[PD] = y[PD] + prm[MN] / a * (znew - zd)
                y[ZD] = znew
            phase = 0
            led[L_LO] += e0 - _kinetic(prm, y, 0)
            n_ev = _record(ev, n_ev, t, EV_LO, y, work, before)
    if has[G_STOP] and y[PD] <= 0:
        y[P] = prm[PMIN]
        e0 = _kinetic(prm, y, phase)
        m_x = prm[MBN] if phase == 1 else prm[MBNT]
        y[ZD] = y[ZD] - prm[MN] / m_x * y[PD]
        y[PD] = 0.0
        led[L_STOP] += e0 - _kinetic(prm, y, phase)
        n_ev = _record(ev, n_ev, t, EV_STOP, y, work, before)
    if has[G_VELZ]:
        y[ZD] = 0.0
        n_ev = _record(ev, n_ev, t, EV_APEX if phase == 0 else EV_BOTTOM, y, work, before)
    if has[G_VELP]:
        y[PD] = 0.0
        n_ev = _record(ev, n_ev, t, EV_PDZ, y, work, before)
    for gk in (G_UNLOCK, G_SLIPZ, G_SLIPP, G_RELEASE, G_TORQUE):
        if has[gk]:
            n_ev = _record(ev, n_ev, t, _GUARD_EVENT[gk], y, work, before)
    return phase, n_ev, hop


@njit(cache=True, **LEAN)
def _eval3(c: np.ndarray, t: float, deriv: bool) -> tuple[float, float]:
    """The polynomial (or its derivative) at t, and the slope of that."""
    f = 0.0
    df = 0.0
    d2 = 0.0
    for k in range(c.shape[0] - 1, -1, -1):
        d2 = d2 * t + 2.0 * df
        df = df * t + f
        f = f * t + c[k]
    return (df, d2) if deriv else (f, df)


@njit(cache=True, **LEAN)
def _root(c: np.ndarray, deriv: bool, s0: float, hi: float) -> float:
    """The zero on (0, hi] of the polynomial (or of its derivative), the sign at 0 taken as
    s0, to 1e-15 s, from the side past it: Newton's method kept inside the bracket, with
    bisection where Newton leaves it (a few iterations instead of bisection's 45)."""
    lo = 0.0
    x = hi
    for _ in range(100):
        if hi - lo <= 1e-15:
            break
        f, df = _eval3(c, x, deriv)
        if s0 * f > 0:
            lo = x
        else:
            hi = x
        if hi - lo <= 1e-15:
            break
        xn = x - f / df if df != 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        elif abs(xn - x) <= 4e-16:  # converged: close the bracket around it
            a = max(lo, xn - 1e-15)
            b = min(hi, xn + 1e-15)
            fa = _eval3(c, a, deriv)[0]
            fb = _eval3(c, b, deriv)[0]
            if s0 * fa > 0 and s0 * fb <= 0:
                lo = a
                hi = b
                for _ in range(8):  # to 1e-15 as the bisection does
                    if hi - lo <= 1e-15:
                        break
                    mid = 0.5 * (lo + hi)
                    if s0 * _eval3(c, mid, deriv)[0] > 0:
                        lo = mid
                    else:
                        hi = mid
                break
            xn = 0.5 * (lo + hi)
        x = xn
    return hi


@njit(cache=True, fastmath=FAST, **LEAN)
def _pair(V: np.ndarray, u: np.ndarray, v: np.ndarray, t: float, pw: np.ndarray) -> float:
    """The integral over [0, t] of (u . y)(v . y) for y(s) = sum_k s^k V[k], in O(order^2)
    (``pw``: three rows of scratch, 2 x MAX_ORDER wide)."""
    n = V.shape[0]
    w = pw[0, :2 * n]
    tp = t
    for e in range(1, 2 * n + 1):
        w[e - 1] = tp / e
        tp *= t
    a = pw[1, :n]
    b = pw[2, :n]
    for j in range(n):
        sa = 0.0
        sb = 0.0
        for i in range(NY):
            sa += u[i] * V[j, i]
            sb += v[i] * V[j, i]
        a[j] = sa
        b[j] = sb
    acc = 0.0
    for j in range(n):
        if a[j] == 0.0:
            continue
        inner = 0.0
        for l in range(n):
            inner += b[l] * w[j + l]
        acc += a[j] * inner
    return acc


@njit(cache=True, fastmath=FAST, **LEAN)
def _quad(y: np.ndarray, Q: np.ndarray) -> float:
    acc = 0.0
    for i in range(NY):
        row = 0.0
        for j in range(NY):
            row += Q[i, j] * y[j]
        acc += y[i] * row
    return acc


@njit(cache=True, fastmath=FAST, **LEAN)
def _guard_series(GS: np.ndarray, y: np.ndarray, order: int, n_g: int, cT: np.ndarray,
                  s0: np.ndarray) -> None:
    """Into cT[i, k] the k-th Taylor coefficient of guard i from y (GS @ y, one row per guard
    so a guard's polynomial is contiguous), and into s0 the side each starts on."""
    for kk in range(order):
        for i in range(n_g):
            acc = 0.0
            for j in range(NY):
                acc += GS[kk * n_g + i, j] * y[j]
            cT[i, kk] = acc
    for i in range(n_g):
        s0[i] = _start_sign(cT[i, 0], cT[i, 1] if order > 1 else 0.0,
                            2.0 * cT[i, 2] if order > 2 else 0.0)


@njit(cache=True, fastmath=FAST, **LEAN)
def _transition(S: np.ndarray, order: int, step: float, keys: np.ndarray, mats: np.ndarray,
                nxt: np.ndarray) -> int:
    """Which of the mode's two kept matrices (``mats[j]``) is exp(A step) from its series
    (Horner over the matrices): one kept for the last step lengths asked for, or made in the
    place of the older. The same length gives the same matrix whether it was kept or made
    anew."""
    for j in range(2):
        if keys[j] == step:
            return j
    j = nxt[0]
    nxt[0] = 1 - j
    M = mats[j]
    top = (order - 1) * NY
    for q in range(NY):
        for c in range(NY):
            M[q, c] = S[top + q, c]
    for kk in range(order - 2, -1, -1):
        for q in range(NY):
            for c in range(NY):
                M[q, c] = M[q, c] * step + S[kk * NY + q, c]
    keys[j] = step
    return j


@njit(cache=True, fastmath=FAST, **LEAN)
def _short_step(y: np.ndarray, step: float, S: np.ndarray, GS: np.ndarray, n_g: int,
                order: int, s0: np.ndarray, cT: np.ndarray, keys: np.ndarray,
                mats: np.ndarray, nxt: np.ndarray, y_new: np.ndarray) -> bool:
    """The state ``step`` (shorter than the grid step) ahead into ``y_new``, and whether no
    guard can have reached zero on the way: each keeps its side at the end, is not at zero
    there, and did not start towards zero to end moving away (the grid jump's test). Leaves
    the first three terms of each guard's series in ``cT`` and their start sides in ``s0``."""
    _guard_series(GS, y, min(order, 3), n_g, cT, s0)
    _mv_into(mats[_transition(S, order, step, keys, mats, nxt)], y, NY, y_new)
    for i in range(n_g):
        if s0[i] == 0.0:
            continue
        g = 0.0
        d = 0.0
        for q in range(NY):
            g += GS[i, q] * y_new[q]
            if order > 1:
                d += GS[n_g + i, q] * y_new[q]
        d0 = cT[i, 1] if order > 1 else 0.0
        if (s0[i] * g <= 0.0 or abs(g) <= NEAR_ZERO
                or (s0[i] * d0 < 0.0 and s0[i] * d > 0.0)):
            return False
    return True


@njit(cache=True, fastmath=FAST, **LEAN)
def _advance(y0: np.ndarray, t0: float, t_end: float, h: float, P: np.ndarray,
             GP: np.ndarray, GAP: np.ndarray, C: np.ndarray, CD: np.ndarray, S: np.ndarray,
             GS: np.ndarray, n_g: int, order: int, tau: np.ndarray, r: float, dvec: np.ndarray,
             c_damp: float, damping: bool, ledger: bool, cT: np.ndarray, vec: np.ndarray,
             VS: np.ndarray, pw: np.ndarray, flags: np.ndarray, dt_keys: np.ndarray,
             dt_mats: np.ndarray, dt_next: np.ndarray, W0: np.ndarray, Wd: np.ndarray,
             G: np.ndarray, GA: np.ndarray, built: np.ndarray, scr: np.ndarray):
    """Advance from ``y0`` at ``t0`` towards ``t_end`` in one mode: jump over grid steps in
    which no guard comes near zero, then locate the first crossing on the series. The
    buffers are the store's scratch (:func:`new_store`).

    Returns (event, t, motor_work, damping_loss); the state reached is in the store's
    ``vec[W_YNEW]``. ``event`` is False when ``t_end`` was reached; otherwise ``flags[0]``
    flags the guards that reached zero at ``t``. The damping
    loss is integrated only with ``damping`` (the batch leaves it out), the motor work only with
    ``ledger`` (a replay or a search that needs only states and events leaves it out; the
    states are the same either way).

    A step shorter than the grid step (a replay's sample period, the rest of a run up to its
    end) is first taken whole with the mode's transition matrix for its length
    (:func:`_transition`) and its guards checked at both ends as on the grid: only where one
    may reach zero are its series and roots computed. ``dt_keys``, ``dt_mats`` and
    ``dt_next`` are the mode's kept transitions. The grid tables are extended
    (:func:`_extend`, from ``W0``, ``Wd``, ``G``, ``GA``; ``built[0]`` steps exist) where a
    jump first reaches a step not built yet."""
    y = vec[W_YA, :NY]
    other = vec[W_YB, :NY]  # the grid jump's product goes here, then the two swap
    _copy(y, y0, NY)
    t = t0
    work = 0.0
    damp = 0.0
    e_pd = vec[W_EPD, :NY]
    hits = flags[0, :n_g]
    hits[:] = False
    s0 = vec[W_S0]
    dprev = vec[W_DPREV]
    roots = vec[W_ROOTS]
    y_new = vec[W_YNEW, :NY]
    while True:
        remaining = t_end - t
        if remaining <= 1e-15:
            _copy(y_new, y, NY)
            return False, t_end, work, damp
        m = min(int(remaining / h * (1.0 + 1e-12)), N_STEPS)
        if m > 0:
            # a jump over grid steps needs only each guard's start side and rate; the whole
            # series only where a crossing is located (each coefficient is the same either way)
            _guard_series(GS, y, min(order, 3), n_g, cT, s0)
            k = m
            for i in range(n_g):  # guard rates at the previous grid point
                dprev[i] = cT[i, 1] if order > 1 else 0.0
            for j in range(m):
                if j == built[0]:
                    _extend(P, GP, GAP, C, CD, W0, Wd, G, GA, n_g, damping, built,
                            min(N_STEPS, 2 * j), scr)
                bad = False
                for i in range(n_g):
                    row = j * n_g + i
                    g = 0.0
                    d = 0.0
                    for q in range(NY):
                        g += GP[row, q] * y[q]
                        d += GAP[row, q] * y[q]
                    if s0[i] != 0.0 and (s0[i] * g <= 0.0 or abs(g) <= NEAR_ZERO
                                         or (s0[i] * dprev[i] < 0.0 and s0[i] * d > 0.0)):
                        bad = True
                    dprev[i] = d
                if bad:
                    k = j
                    break
            if k > 0:
                if ledger:
                    work += _quad(y, C[k - 1])
                if damping:
                    damp += _quad(y, CD[k - 1])
                _mv_into(P[k - 1], y, NY, other)
                y, other = other, y
                t += k * h
                if k == m:
                    continue
            _guard_series(GS, y, order, n_g, cT, s0)
            step = h
        else:
            step = remaining
            if _short_step(y, step, S, GS, n_g, order, s0, cT, dt_keys, dt_mats, dt_next,
                           y_new):
                if ledger or damping:
                    _mv_into(S, y, order * NY, VS.reshape(MAX_ORDER * NY))
                    if ledger:
                        work += _pair(VS[:order], tau, e_pd, step, pw) / r
                    if damping:
                        damp += c_damp * _pair(VS[:order], dvec, dvec, step, pw)
                _copy(y, y_new, NY)
                t += step
                continue
            _guard_series(GS, y, order, n_g, cT, s0)  # a guard may reach zero: its roots
        t_first = np.inf
        for i in range(n_g):
            roots[i] = np.inf
            s = s0[i]
            if s == 0.0:  # identically zero in this mode (a tie held by a stop)
                continue
            c = cT[i, :order]
            g_end = _horner(c, step)
            if s * g_end <= 0.0:
                roots[i] = _root(c, False, s, step)
            else:
                # turned back: check the extremum (its end rate only when it started towards 0)
                if s * c[1] < 0.0 and s * _dhorner(c, step) > 0.0:
                    t_star = _root(c, True, -s, step)
                    if s * _horner(c, t_star) <= 0.0:
                        roots[i] = _root(c, False, s, t_star)
            if roots[i] < t_first:
                t_first = roots[i]
        _mv_into(S, y, order * NY, VS.reshape(MAX_ORDER * NY))  # row kk * NY + q: V[kk, q]
        V = VS[:order]
        t_piece = step if t_first == np.inf else t_first
        if ledger:
            work += _pair(V, tau, e_pd, t_piece, pw) / r
        if damping:
            damp += c_damp * _pair(V, dvec, dvec, t_piece, pw)
        y_new[:] = 0.0
        for kk in range(order - 1, -1, -1):
            for q in range(NY):
                y_new[q] = y_new[q] * t_piece + V[kk, q]
        if t_first == np.inf:
            _copy(y, y_new, NY)
            t += step
            continue
        for i in range(n_g):
            hits[i] = roots[i] <= t_first + 1e-12
        return True, t + t_first, work, damp


@njit(cache=True, **LEAN)
def run(st, prm: np.ndarray, law: np.ndarray, pv: np.ndarray,
        y: np.ndarray, t: float, phase: int, m: int, t_end: float, h: float, ev: np.ndarray,
        led: np.ndarray, stance_work: float, damping: bool, stop_when_full: bool,
        stop_hops: int = 0, ledger: bool = True) -> tuple[int, float, int, int, int, int, float]:
    """From ``y`` (augmented, 6; updated in place) at ``t`` in ``phase`` and mode ``m`` (-1:
    select it) to ``t_end``, events into ``ev``, the ledger into ``led``.

    Returns (status, t, phase, m, n_events, hops, stance_motor_work). With
    ``stop_when_full`` it returns status 4 between two events when ``ev`` is nearly full (call
    again to go on); without, events past its end are counted, not kept (status 4 at the end).
    With ``stop_hops`` > 0 it returns at the touchdown that makes that many in this call.
    Without ``ledger`` the motor work is not integrated (zero in the ledger and the events).
    Status S_BUILD: a mode is to be built first (:func:`build_pending`); the state is where
    the run got to, and a call from there (mode -1) goes on.
    """
    prm_eta = prm[ETA]
    n_ev = 0
    hops = 0
    same_instant = 0
    if m < 0:
        m = select(st, prm, law, pv, phase, y, h)
    while True:
        if m == NEED_MODE:
            return S_BUILD, t, phase, -1, n_ev, hops, stance_work
        if m < 0:
            return (3 if m == -1 else 2), t, phase, m, n_ev, hops, stance_work
        if stop_when_full and n_ev > ev.shape[0] - 16:
            return 4, t, phase, m, n_ev, hops, stance_work
        n = st[3][m]
        order = st[11][m]
        event, t_new, work, damp = _advance(
            y, t, t_end, h, st[9][m], st[14][m], st[15][m], st[10][m], st[18][m], st[16][m],
            st[17][m], n, order, st[5][m], prm[R], st[19][m], prm[CC], damping, ledger,
            st[22], st[23], st[24], st[25], st[26], st[28][0][m], st[28][1][m],
            st[28][2][m:m + 1], st[29][1][m], st[29][2][m], st[2][m], st[29][3][m],
            st[29][0][m:m + 1], st[29][4])
        y_new = st[23][W_YNEW, :NY]
        hits = st[26][0, :n]
        fr = st[20][m]
        led[L_MOTOR] += work
        led[L_SCREW] += (1.0 - prm_eta) * work
        led[L_DAMP] += damp
        led[L_FRICTION] += fr[0] * (y_new[Z] - y[Z]) + fr[1] * (y_new[P] - y[P])
        if phase == 1:
            stance_work += work
        dt = t_new - t
        _copy(y, y_new, NY)
        t = t_new
        if not event:
            status = 4 if n_ev > ev.shape[0] else 0
            return status, t, phase, m, min(n_ev, ev.shape[0]), hops, stance_work
        same_instant = same_instant + 1 if dt <= 1e-12 else 0
        if same_instant > ZENO_LIMIT:
            return 1, t, phase, m, min(n_ev, ev.shape[0]), hops, stance_work
        phase, n_ev, hop = _handle(st[3], st[4], st[12], prm, m, hits, y, phase, t, ev, n_ev,
                                   stance_work, led, st[26][1, :9], st[23][W_BEFORE, :NY])
        hops += hop
        m = select(st, prm, law, pv, phase, y, h)
        if stop_hops > 0 and hops >= stop_hops and m != NEED_MODE:
            status = 4 if n_ev > ev.shape[0] else 0
            return status, t, phase, m, min(n_ev, ev.shape[0]), hops, stance_work


@njit(cache=True, **LEAN)
def run_pieces(st, pv: np.ndarray, prm: np.ndarray, law: np.ndarray, y: np.ndarray,
               inputs: np.ndarray, ends: np.ndarray, reselect: bool, h: float, ev: np.ndarray,
               samples: np.ndarray, stop_hops: int, ledger: bool, led: np.ndarray,
               ri: np.ndarray, rf: np.ndarray) -> int:
    """One run of the batch on the store ``st`` of its (prm, law), from y (augmented, 6; it
    ends as the final state) through pieces k = 0, 1, ...: the held input ``inputs[k]`` up to
    the time ``ends[k]`` (ascending; a piece ending at or before the run's time is empty). At
    the end of each piece ``samples[k]`` gets z, zdot, p, pdot, the phase and the applied
    torque. With ``reselect`` the mode is selected anew at every piece, as a new held input
    asks (:meth:`hopper_sim.hybrid.HybridSimulator.set_input`). With ``stop_hops`` > 0 the
    run ends at that touchdown; the pieces after it sample the state there. ``led`` is the
    ledger.

    Where it is, in and out: ``ri`` = (next piece, phase, mode, events, hops, status so far),
    ``rf`` = (t, stance motor work); start with (0, phase0, -1, 0, 0, 0) and (t0, 0). Returns
    the status: S_BUILD means a mode is to be built (:func:`build_pending`) and the call made
    again to go on; otherwise the run is over, events past the end of ``ev`` counted, not
    kept (status 4)."""
    cap = ev.shape[0]
    k0, phase, m, n_total, hops, status = ri[0], ri[1], ri[2], ri[3], ri[4], ri[5]
    t, work = rf[0], rf[1]
    k = k0
    out = -1
    while k < inputs.shape[0]:
        if inputs[k] != y[U] or reselect:
            y[U] = inputs[k]
            m = -1
        if ends[k] > t and (stop_hops <= 0 or hops < stop_hops):
            s, t, phase, m, n_ev, hp, work = run(st, prm, law, pv, y, t, phase, m, ends[k], h,
                                                 ev[min(n_total, cap):], led, work, False,
                                                 False, stop_hops - hops if stop_hops > 0
                                                 else 0, ledger)
            n_total += n_ev
            hops += hp
            if s == 4:
                status = 4
                n_total = cap + 1
            elif s != 0:
                out = s
                break
        if m < 0:
            m = select(st, prm, law, pv, phase, y, h)
            if m < 0:
                out = S_BUILD if m == NEED_MODE else (3 if m == -1 else 2)
                break
        _copy(samples[k], y, 4)
        samples[k, 4] = phase
        samples[k, 5] = _dot6(st[5][m], y)
        k += 1
    if out < 0:
        out = 4 if n_total > cap else status
    ri[0] = k
    ri[1] = phase
    ri[2] = m
    ri[3] = n_total
    ri[4] = hops
    ri[5] = status
    rf[0] = t
    rf[1] = work
    return out


@njit(cache=True, parallel=True)
def run_batch(stores, slots: np.ndarray, prms: np.ndarray, laws: np.ndarray, starts: np.ndarray,
              y0s: np.ndarray,
              phases: np.ndarray, t0s: np.ndarray, inputs: np.ndarray, ends: np.ndarray,
              reselect: bool, h: float, ev: np.ndarray, n_ev: np.ndarray, status: np.ndarray,
              y_end: np.ndarray, phase_end: np.ndarray, work: np.ndarray, hops: np.ndarray,
              samples: np.ndarray, stop_hops: int, ledger: bool) -> None:
    """run_pieces for every set i, in parallel over the machine's cores by group: the sets
    ``starts[g]`` to ``starts[g + 1] - 1`` share the robot ``prms[g]`` and law ``laws[g]``,
    and with them the modes built, in the store ``stores[slots[g]]`` (a typed list; no two
    groups may share one: they run at once)."""
    for g in prange(prms.shape[0]):
        st = stores[slots[g]]
        pv = pieces(prms[g], laws[g])
        led = np.zeros(len(LEDGER_NAMES))
        ri = np.zeros(6, np.int64)
        rf = np.zeros(2)
        for i in range(starts[g], starts[g + 1]):
            y_end[i] = y0s[i]
            led[:] = 0.0
            ri[:] = 0
            ri[1] = phases[i]
            ri[2] = -1
            rf[0] = t0s[i]
            rf[1] = 0.0
            while True:
                s = run_pieces(st, pv, prms[g], laws[g], y_end[i], inputs[i], ends[i],
                               reselect, h, ev[i], samples[i], stop_hops, ledger, led, ri, rf)
                if s != S_BUILD:
                    break
                s = build_pending(st, prms[g], laws[g], h)
                if s < 0:
                    s = -s
                    break
            status[i] = s
            n_ev[i] = min(ri[3], ev.shape[1])
            ph, w, hp = ri[1], rf[1], ri[4]
            phase_end[i] = ph
            work[i] = w
            hops[i] = hp
