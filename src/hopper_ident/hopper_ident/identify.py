"""Identify model parameters from a recorded run by least squares on its trajectories.

Multiple shooting over the hops: every apex-to-apex hop is replayed through the exact simulator
with the recorded torque, from its own initial state, and the body height and actuator length of
the replay are compared with the measured ones at every sample. The fitted parameters are shared
by all hops; each hop's initial state (z, zdot, p, pdot) is fitted too, so that one hop's error
does not carry into the next and the quantised encoders need no differentiation. The Jacobian is
sparse (a hop's residuals depend on its own initial state and the shared parameters only): one
perturbed vector gives a component of every hop's initial state at once, and a Jacobian's
perturbed vectors are replayed as one batch on the compiled engine (:class:`_Jacobian`).

Residuals are weighted per channel by their noise level: a first pass with nominal levels, then
again with each channel's residual RMS (feasible generalised least squares), so the reported
confidence intervals come from the data's own scatter.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csc_matrix
from threadpoolctl import threadpool_limits

from hopper_ident.replay import (
    Recording,
    Trace,
    local_state,
    plan_replays,
    replay_samples,
    replay_stepwise,
    require_hops,
    safe_replay,
    torque_lag,
    with_lag,
)
from hopper_sim.batch import use_cores
from hopper_sim.model import ModelError, State
from hopper_sim.params import MODEL_KEYS, HopperParams, ParameterError

DEFAULT_FIT = ("F_p", "F_z", "F_a", "c")
NOT_FITTABLE = frozenset({"g", "l0", "s0", "p_min"})  # geometry and gravity: measure them
NOMINAL_SIGMA = (1e-4, 1e-5)   # m: first-pass noise levels of z and p
STATE_SCALE = (1e-3, 1e-2, 1e-4, 1e-2)  # typical corrections of z, zdot, p, pdot
MIN_HOPS = 3
CI_LIMIT = 0.5     # a 95 % half-width above this fraction of the estimate: not identifiable
CORR_LIMIT = 0.995  # |correlation| above this: not separable
START_INSIDE = 0.1  # of the parameter's scale
AT_BOUND = 1e-6     # of the scale: an estimate this close to its bound is on it
NO_EFFECT = 1e-9    # m: a parameter whose 10 % change moves the trajectories less does not act
MISS = 1.0         # m: residual of a sample the model could not replay (refused start)
DIFF_STEP = 1e-7    # relative finite-difference step of the Jacobians
DIFF_FLOOR = float(np.sqrt(np.finfo(float).eps))  # of max(1, |x|): where DIFF_STEP vanishes
MAX_NFEV = 40       # iterations of each least-squares pass
# The trust-region steps: exact, from a singular value decomposition of the dense Jacobian
# (20 columns for 4 hops, 52 for 12: small). LSMR steps on the sparse Jacobian stopped early
# in the valley that trades stance friction against damping, and where they stopped turned on
# the BLAS kernels' rounding: on one 4-hop fit both passes stopped on the tolerances after 332
# evaluations with OpenBLAS's Haswell kernels and ran out at 40 with its AVX-512 ones (1,484),
# where the exact steps stop on the tolerances with either (349 and 477). The path before
# used LSMR with SciPy's damping term: {"tr_solver": "lsmr", "tr_options": {}}.
SOLVER: dict = {"tr_solver": "exact"}
WEIGHTS_FTOL = 1e-3  # the first joint pass's cost tolerance (the second's: 1e-8)
STARTS = 3          # fits at most: from the given values, then from screened others
MAX_STARTS = 16
SCREEN = 32         # other starting points screened by one replay each
SCREEN_SPAN = 4.0   # they lie within this factor of the given values (log-uniform, Sobol)


class IdentifyError(ValueError):
    """The request cannot be fitted; the message says why."""


def check_names(names: list[str]) -> tuple[str, ...]:
    unknown = [n for n in names if n not in MODEL_KEYS]
    if unknown:
        raise IdentifyError(f"--fit: unknown parameter(s) {', '.join(unknown)}; fittable: "
                            f"{', '.join(sorted(MODEL_KEYS - NOT_FITTABLE))}")
    fixed = [n for n in names if n in NOT_FITTABLE]
    if fixed:
        raise IdentifyError(f"--fit: {', '.join(fixed)} cannot be fitted from hopping "
                            "trajectories here (geometry and gravity: measure them)")
    if len(set(names)) != len(names) or not names:
        raise IdentifyError(f"--fit: give each parameter once (got {','.join(names)})")
    return tuple(names)


def _bounds(name: str) -> tuple[float, float]:
    if name in ("F_p", "F_z", "F_a", "c"):
        return 0.0, np.inf
    if name == "eta":
        return 1e-3, 1.0
    return 1e-9, np.inf


class Evaluator:
    """Residuals of the hop replays for a vector ``[fitted params..., x0 of hop 0, ...]``."""

    def __init__(self, rec: Recording, base: HopperParams, names: tuple[str, ...],
                 segments: list[tuple[int, int]], stepwise: bool = False) -> None:
        self.rec, self.base, self.names, self.segments = rec, base, names, segments
        self.sigma = np.array(NOMINAL_SIGMA)
        self.stepwise = stepwise
        self.plan = plan_replays(rec, segments)
        self._made: dict[bytes, HopperParams] = {}
        self._gather()

    def params(self, theta: np.ndarray) -> HopperParams:
        """The model at the fitted values ``theta`` (ParameterError where they are invalid).
        The last ones made are kept: most points of a Jacobian perturb an initial state only,
        so they share the parameters (and one engine row) with the point it is taken at."""
        key = np.asarray(theta, dtype=float).tobytes()
        prm = self._made.get(key)
        if prm is None:
            prm = self.base.replace(**{n: float(v) for n, v in zip(self.names, theta)})
            if len(self._made) >= 64:
                self._made.clear()
            self._made[key] = prm
        return prm

    def segment_residuals(self, theta: np.ndarray, j: int) -> np.ndarray:
        a, b = self.segments[j]
        k = len(self.names) + 4 * j
        try:
            prm = self.params(theta[:len(self.names)])
        except ParameterError:
            return np.full(2 * (b - a), MISS)
        x0 = State.from_array(theta[k:k + 4])
        if self.stepwise:
            try:
                tr: Trace | None = replay_stepwise(prm, self.rec, a, b, x0)
            except ModelError:
                tr = None
        else:
            tr = safe_replay(prm, self.rec, a, b, x0)
        return self._residuals(tr, a, b)

    def _residuals(self, tr: Trace | None, a: int, b: int) -> np.ndarray:
        if tr is None:
            return np.full(2 * (b - a), MISS)
        rz = (tr.z[1:] - self.rec.z[a + 1:b + 1]) / self.sigma[0]
        rp = (tr.p[1:] - self.rec.p[a + 1:b + 1]) / self.sigma[1]
        return np.concatenate([rz, rp])

    def residuals_many(self, thetas: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The whole residual vector of every theta: all hops of all of them in one batch, the
        residuals taken from the engine's samples at once (as :meth:`_residuals` takes them
        from each replay's trace, so bit for bit the same)."""
        ng, hops = len(self.names), len(self.segments)
        prms, good = [], []
        for t, theta in enumerate(thetas):
            try:
                prms.extend([self.params(theta[:ng])] * hops)
            except ParameterError:
                continue
            good.append(t)
        out = [np.full(len(self._meas), MISS) for _ in thetas]
        if not good:
            return out
        x0s = np.concatenate([thetas[t][ng:] for t in good]).reshape(-1, 4)
        samples, errors = replay_samples(prms, x0s, self.plan.repeat(len(good)))
        width = samples.shape[1]
        at = self._at[None, :] + (np.arange(len(good)) * hops * width)[:, None]
        sigma = np.where(self._of_z, self.sigma[0], self.sigma[1])
        res = (samples.reshape(-1, 6)[at, self._column] - self._meas) / sigma
        for g, t in enumerate(good):
            out[t] = res[g]
            for j in range(hops):
                if errors[g * hops + j] is not None:
                    out[t][self._rows[j]] = MISS
        return out

    def _gather(self) -> None:
        """Where each residual's replayed value lies in one theta's block of the engine's
        samples (flattened: hop j's piece k is row j * width + k), its column (z or p), the
        measurement it is compared with and each hop's span of the residual vector."""
        width = self.plan.ends.shape[1]
        at, column, meas, rows, start = [], [], [], [], 0
        for j, (a, b) in enumerate(self.segments):
            k = np.arange(width)[self.plan.sample_index(j, b - a)][1:] + j * width
            rows.append(slice(start, start + 2 * (b - a)))
            start += 2 * (b - a)
            at += [k, k]
            column += [np.zeros(b - a, dtype=np.int64), np.full(b - a, 2)]
            meas += [self.rec.z[a + 1:b + 1], self.rec.p[a + 1:b + 1]]
        self._at, self._column = np.concatenate(at), np.concatenate(column)
        self._meas, self._rows = np.concatenate(meas), rows
        self._of_z = self._column == 0


class _Jacobian:
    """Forward-difference Jacobian of the residuals, as ``least_squares(jac=...)`` calls it.

    Column c's residuals are the rows ``rows[c]`` (a hop's own rows for its initial state, all
    rows for a shared parameter). Columns whose rows do not overlap are perturbed together, so
    that one perturbed vector gives several columns (greedily, in column order: each shared
    parameter alone, each component of the hops' initial states for all hops at once), and the
    vectors of one Jacobian are evaluated together by ``many`` (one batch on the engine, or one
    after another). The differences are those ``least_squares`` takes with ``jac_sparsity``:
    the step ``DIFF_STEP`` relative (``DIFF_FLOOR`` where that vanishes), one-sided away from a
    bound, and the sparse matrix by rows (``dense``: as an array, for exact steps)."""

    def __init__(self, fun, rows: Sequence[tuple[int, int]], lo: Sequence[float],
                 hi: Sequence[float], many, dense: bool = False) -> None:
        self._fun, self._many, self._dense = fun, many, dense
        self.rows = [(int(a), int(b)) for a, b in rows]
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.m = max(b for _, b in self.rows)
        self._indptr = np.concatenate([[0], np.cumsum([b - a for a, b in self.rows])])
        self._indices = np.concatenate([np.arange(a, b) for a, b in self.rows])
        self.groups: list[list[int]] = []
        taken: list[list[tuple[int, int]]] = []
        for c, (a, b) in enumerate(self.rows):
            for g, spans in enumerate(taken):
                if all(b <= a2 or b2 <= a for a2, b2 in spans):
                    self.groups[g].append(c)
                    spans.append((a, b))
                    break
            else:
                self.groups.append([c])
                taken.append([(a, b)])
        self._last: tuple[bytes, np.ndarray] | None = None

    def fun(self, x: np.ndarray) -> np.ndarray:
        f = self._fun(x)
        self._last = (x.tobytes(), f)
        return f

    def __call__(self, x: np.ndarray):
        if self._last is not None and self._last[0] == x.tobytes():
            f0 = self._last[1]
        else:
            f0 = self.fun(x)
        sign = np.where(x >= 0.0, 1.0, -1.0)
        h = DIFF_STEP * sign * np.abs(x)
        h = np.where((x + h) - x == 0.0, DIFF_FLOOR * sign * np.maximum(1.0, np.abs(x)), h)
        h = np.where((x + h > self.hi) | (x + h < self.lo), -h, h)
        dx = (x + h) - x
        points = []
        for cols in self.groups:
            pt = x.copy()
            pt[cols] += h[cols]
            points.append(pt)
        res = self._many(points)
        n = len(self.rows)
        data = [np.empty(0)] * n
        for cols, r in zip(self.groups, res):
            for c in cols:
                a, b = self.rows[c]
                data[c] = (r[a:b] - f0[a:b]) / dx[c]
        # by rows, the form the solver's products take it in (their sums in its order)
        jac = csc_matrix((np.concatenate(data), self._indices, self._indptr),
                         shape=(self.m, n))
        return jac.toarray() if self._dense else jac.tocsr()


_WORKER: Evaluator | None = None


def _init_worker(ev: Evaluator) -> None:
    global _WORKER
    _WORKER = ev


def _chunk(args: tuple[np.ndarray, np.ndarray, list[int]]) -> list[np.ndarray]:
    theta, sigma, js = args
    assert _WORKER is not None
    _WORKER.sigma = sigma
    return [_WORKER.segment_residuals(theta, j) for j in js]


@dataclass
class FitResult:
    names: tuple[str, ...]
    start: dict[str, float]
    estimate: dict[str, float]
    std: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    not_identifiable: dict[str, str]      # name -> why
    correlation: np.ndarray
    rms_before: tuple[float, float]       # m, z and p residual RMS at the start values
    rms_after: tuple[float, float]
    sensitivity: dict[str, tuple[float, float]]  # m, RMS change of z and p per 10 % change
    hops: int
    samples: int
    evaluations: int
    segments: list[tuple[int, int]] = field(default_factory=list)
    x0: np.ndarray | None = None           # fitted initial state per hop, (hops, 4)
    lag: int = 0                           # samples the torque was found to act late
    lag_errors: dict[int, float] = field(default_factory=dict)  # z RMS [m] per lag tried
    correlation_time: float = 1.0  # samples: the residuals' (the intervals are widened by it)
    # every fit made: its start and its z and p residual RMS [m] (the first: the given values)
    tried: list[tuple[dict[str, float], tuple[float, float]]] = field(default_factory=list)
    # of the kept fit's two joint passes, those that ran out of evaluations (MAX_NFEV) before
    # the solver's tolerances held
    exhausted: int = 0


def identify(rec: Recording, base: HopperParams, names: tuple[str, ...] = DEFAULT_FIT,
             workers: int | None = None, max_hops: int | None = None,
             progress=None, stepwise: bool = False, starts: int = STARTS) -> FitResult:
    """Fit ``names`` (starting from ``base``) to the recording; see the module docstring.

    The replays run on the compiled engine, every Jacobian's finite differences (all hops,
    all perturbed vectors) as one batch over ``workers`` cores (default: all). ``stepwise``
    is the reference path instead: each hop replayed on the single-run simulator, the
    Jacobian's points one after another, the hops over ``workers`` local processes.

    ``starts`` fits at most: from ``base``'s values, then, where that fit ended in a local
    minimum (values far from the truth can), from up to ``starts - 1`` other starting points
    that replay the bag closer than its estimates (:func:`_other_starts`); the fit with the
    smallest residual wins.

    The solver's linear algebra runs on one BLAS thread: OpenBLAS's idle threads spin for a
    while after each call, and beside the engine's threads on the same cores they made every
    replay two to four times slower."""
    with threadpool_limits(limits=1, user_api="blas"):
        return _identify(rec, base, names, workers, max_hops, progress, stepwise, starts)


def _identify(rec: Recording, base: HopperParams, names: tuple[str, ...], workers: int | None,
              max_hops: int | None, progress, stepwise: bool, starts: int) -> FitResult:
    names = check_names(list(names))
    if not 1 <= starts <= MAX_STARTS:
        raise IdentifyError(f"--starts = {starts}: allowed range is [1, {MAX_STARTS}]")
    if max_hops is not None and max_hops < MIN_HOPS:
        raise IdentifyError(f"--max-hops = {max_hops}: allowed range is [{MIN_HOPS}, inf)")
    segs = require_hops(rec, MIN_HOPS)
    if max_hops is not None:
        segs = segs[:max_hops]
    lag, lag_errors = torque_lag(rec, base, segs)
    rec = with_lag(rec, lag)
    ev = Evaluator(rec, base, names, segs, stepwise=stepwise)
    ng = len(names)
    x0 = [local_state(rec, a, base) for a, _ in segs]
    theta0 = np.concatenate([[getattr(base, n) for n in names]] + [np.array(x) for x in x0])
    # the nut cannot start below its end stop (the model refuses it)
    lo = [_bounds(n)[0] for n in names] + [-np.inf, -np.inf, base.p_min, -np.inf] * len(segs)
    hi = [_bounds(n)[1] for n in names] + [np.inf] * 4 * len(segs)
    scale = np.concatenate([[max(abs(v), 1.0) for v in theta0[:ng]],
                            np.tile(STATE_SCALE, len(segs))])
    # a parameter starting on its bound (the paper's F_a = 0) starts a little inside it, so that
    # the first steps can move it either way
    theta0[:ng] = np.maximum(theta0[:ng], np.array(lo[:ng]) + START_INSIDE * scale[:ng])
    rows = [2 * (b - a) for a, b in segs]
    offsets = np.concatenate([[0], np.cumsum(rows)])
    # every residual depends on the shared parameters and on its own hop's initial state
    rows_of = [(0, int(offsets[-1]))] * ng + [(int(offsets[j]), int(offsets[j + 1]))
                                              for j in range(len(segs)) for _ in range(4)]
    procs = workers if workers is not None else min(os.cpu_count() or 1, 4)
    if not stepwise:
        use_cores(workers)
    pool = (ProcessPoolExecutor(procs, initializer=_init_worker, initargs=(ev,))
            if stepwise and procs > 1 else None)
    calls = [0]

    def count(k: int) -> None:
        calls[0] += k
        if progress is not None:
            progress(calls[0])

    def fun(theta: np.ndarray) -> np.ndarray:
        if not stepwise:
            count(1)
            return ev.residuals_many([theta])[0]
        calls[0] += 1
        parts: list[np.ndarray]
        if pool is None:
            parts = [ev.segment_residuals(theta, j) for j in range(len(segs))]
        else:
            chunks = [list(range(len(segs)))[w::procs] for w in range(procs)]
            done = pool.map(_chunk, [(theta, ev.sigma, c) for c in chunks])
            parts = [np.empty(0)] * len(segs)
            for c, res in zip(chunks, done):
                for j, r in zip(c, res):
                    parts[j] = r
        if progress is not None:
            progress(calls[0])
        return np.concatenate(parts)

    def many(thetas: list[np.ndarray]) -> list[np.ndarray]:
        """The residual vectors of a Jacobian's points: one batch, or one after another."""
        if stepwise:
            return [fun(th) for th in thetas]
        count(len(thetas))
        return ev.residuals_many(thetas)

    def channel_rms(r: np.ndarray) -> tuple[float, float]:
        z = np.concatenate([r[offsets[j]:offsets[j] + rows[j] // 2] for j in range(len(segs))])
        p = np.concatenate([r[offsets[j] + rows[j] // 2:offsets[j + 1]]
                            for j in range(len(segs))])
        return (float(np.sqrt(np.mean(z ** 2))) * ev.sigma[0],
                float(np.sqrt(np.mean(p ** 2))) * ev.sigma[1])

    def fit_from(theta0: np.ndarray) -> tuple[FitResult, np.ndarray]:
        ev.sigma = np.array(NOMINAL_SIGMA)
        rms_before = channel_rms(fun(theta0))
        opts = dict(bounds=(lo, hi), x_scale=scale, method="trf", xtol=1e-8, ftol=1e-8,
                    gtol=1e-8, max_nfev=MAX_NFEV, **SOLVER)
        dense = SOLVER.get("tr_solver") == "exact"
        # first the hops' initial states alone (the local fits leave velocity errors that the
        # shared parameters would otherwise bend to absorb), then everything together
        head = theta0[:ng]
        with_head = lambda x: np.concatenate([head, x])  # noqa: E731
        states_only = _Jacobian(lambda x: fun(with_head(x)), rows_of[ng:], lo[ng:], hi[ng:],
                                lambda xs: many([with_head(x) for x in xs]), dense)
        states = least_squares(states_only.fun, theta0[ng:], jac=states_only, **{
            **opts, "bounds": (lo[ng:], hi[ng:]),
            "x_scale": scale[ng:], "max_nfev": 10})
        theta0 = np.concatenate([head, states.x])
        full = _Jacobian(fun, rows_of, lo, hi, many, dense)
        # the first pass finds only the channels' weights: a cost settled to 1e-3 in a step
        # gives their RMS to 5e-4
        first = least_squares(full.fun, theta0, jac=full, **{**opts, "ftol": WEIGHTS_FTOL})
        # second pass: weights from each channel's own residual scatter
        ev.sigma = np.maximum(np.array(channel_rms(first.fun)), 1e-8)
        full = _Jacobian(fun, rows_of, lo, hi, many, dense)
        sol = least_squares(full.fun, first.x, jac=full, **opts)
        fit = _summarise(sol, ev, theta0, lo, scale, rms_before, channel_rms(sol.fun), calls[0])
        fit.exhausted = sum(s.status == 0 for s in (first, sol))  # out of evaluations
        return fit, sol.x

    try:
        fits = [fit_from(theta0)]
        begin = [theta0]
        if starts > 1:
            for point in _other_starts(theta0, fits[0][1], lo, hi, ng, starts - 1, many):
                fits.append(fit_from(point))
                begin.append(point)
        # the best by the residual in units of the nominal noise levels (each fit weighted its
        # channels by its own scatter, so its costs are not comparable)
        result, x = min(fits, key=lambda f: _misfit(f[0].rms_after))
        result.evaluations = calls[0]
        result.rms_before = fits[0][0].rms_before  # at the configuration's values
        result.tried = [({n: float(v) for n, v in zip(names, th[:ng])}, f.rms_after)
                        for th, (f, _) in zip(begin, fits)]
        result.sensitivity = _sensitivity(x, ev, channel_rms, many)
        for name, (sz, sp) in result.sensitivity.items():
            if max(sz, sp) < NO_EFFECT:
                result.not_identifiable[name] = (
                    f"a 10 % change moves the replayed z by {sz:.1e} m and p by {sp:.1e} m: "
                    "it does not act in this run")
        result.lag, result.lag_errors = lag, lag_errors
    finally:
        if pool is not None:
            pool.shutdown()
    return result


def _other_starts(theta0: np.ndarray, fitted: np.ndarray, lo: list[float], hi: list[float],
                  ng: int, most: int, residuals) -> list[np.ndarray]:
    """Where the fit from ``theta0`` ended in a local minimum: up to ``most`` starting points
    that replay the bag closer than the fitted values ``fitted`` do, best first, each with the
    hops' initial states of ``theta0`` (none: the fit is not beaten, nothing more is tried).
    The :data:`SCREEN` points scale each parameter by a factor within [1/SCREEN_SPAN,
    SCREEN_SPAN] of its given value (of 1 where it is near zero), on a scrambled Sobol sequence
    with a fixed seed: the same bag gives the same fit. ``residuals`` maps a list of vectors to
    their residual vectors."""
    from scipy.stats import qmc

    u = qmc.Sobol(ng, seed=0).random(SCREEN)
    heads = np.maximum(np.abs(theta0[:ng]), 1.0) * SCREEN_SPAN ** (2.0 * u - 1.0)
    heads = np.clip(heads, np.array(lo[:ng]), np.minimum(np.array(hi[:ng]), 1e300))
    points = [np.concatenate([h, theta0[ng:]]) for h in (fitted[:ng], *heads)]
    cost = [float(np.sum(np.square(r))) for r in residuals(points)]
    better = sorted((c, i) for i, c in enumerate(cost[1:], 1) if c < cost[0])
    return [points[i] for _, i in better[:most]]


def _misfit(rms: tuple[float, float]) -> float:
    """A fit's z and p residual RMS [m] in units of the nominal noise levels."""
    return (rms[0] / NOMINAL_SIGMA[0]) ** 2 + (rms[1] / NOMINAL_SIGMA[1]) ** 2


def correlation_time(res: np.ndarray, segments: Sequence[tuple[int, int]]) -> float:
    """The integrated autocorrelation time (in samples) of the residuals, the larger of the two
    channels': 1 + 2 * the sum of the autocorrelations of lag 1, 2, ... up to the first that is
    not positive (where the estimate turns to noise), averaged over the hops by their length.
    Independent errors give 1; errors shared over k samples about k. The Gauss-Newton
    covariance assumes independent errors: multiplied by this, it holds for correlated ones
    (the variance of a mean of n samples with correlation time k is that of n / k)."""
    from scipy.signal import correlate

    out = []
    for channel in (0, 1):
        total = weight = 0.0
        offset = 0
        for a, b in segments:
            n = b - a
            r = res[offset + channel * n:offset + (channel + 1) * n]
            offset += 2 * n
            r = r - r.mean()
            acf = correlate(r, r, mode="full", method="fft")[n - 1:]
            if n < 2 or acf[0] <= 0.0:
                continue
            acf = acf / acf[0]
            cut = int(np.argmax(acf[1:] <= 0.0)) + 1 if np.any(acf[1:] <= 0.0) else n
            total += n * (1.0 + 2.0 * float(np.sum(acf[1:cut])))
            weight += n
        out.append(total / weight if weight else 1.0)
    return max(1.0, *out)


def _summarise(sol, ev: Evaluator, theta0: np.ndarray, lo: list[float],
               scale: np.ndarray, rms_before: tuple[float, float],
               rms_after: tuple[float, float], calls: int) -> FitResult:
    """Estimates, intervals from the Gauss-Newton covariance and the identifiability verdicts.

    A parameter that ends on its bound is left out of the covariance (its interval is one-sided
    and the data pushed it there)."""
    names, ng = ev.names, len(ev.names)
    jac = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    est = sol.x[:ng]
    on_bound = [i for i in range(ng) if est[i] - lo[i] <= AT_BOUND * scale[i]]
    free = [i for i in range(jac.shape[1]) if i not in on_bound]
    jf = jac[:, free]
    m, n = jf.shape
    # the residuals' variance, times how many neighbouring samples share each one's error (a
    # replay's timing or model error spans many samples; quantisation noise hardly any)
    tau = correlation_time(sol.fun, ev.segments)
    s2 = 2.0 * sol.cost / max(m - n, 1) * tau
    # on columns scaled to unit length: the raw columns span seven decades (a hop's initial
    # height against a friction force), and pinv's cut-off would drop the friction directions
    norms = np.linalg.norm(jf, axis=0)
    norms[norms == 0.0] = 1.0
    js = jf / norms
    cov_f = np.linalg.pinv(js.T @ js) / np.outer(norms, norms) * s2
    var = np.zeros(ng)
    corr = np.full((ng, ng), np.nan)
    gi = [i for i in range(ng) if i not in on_bound]  # global params among the free columns
    for a, i in enumerate(gi):
        var[i] = max(cov_f[a, a], 0.0)
        for b, k in enumerate(gi):
            den = math.sqrt(max(cov_f[a, a], 0.0) * max(cov_f[b, b], 0.0))
            corr[i, k] = cov_f[a, b] / den if den > 0 else np.nan
    std = np.sqrt(var)
    why: dict[str, str] = {}
    for i, nme in enumerate(names):
        half = 1.96 * std[i]
        if i in on_bound:
            why[nme] = (f"it ended on its bound ({lo[i]:g}): the data pull it below, so this run "
                        "holds no evidence of it (or the model misses something it stands in for)")
        elif half > CI_LIMIT * max(abs(est[i]), 1e-3):
            why[nme] = (f"its 95 % interval is +-{half:.3g}, more than {CI_LIMIT:.0%} of the "
                        "estimate: this run hardly excites it, or its misfit hides it")
        else:
            worst = max((k2 for k2 in gi if k2 != i), key=lambda k2: abs(corr[i, k2]),
                        default=None)
            if worst is not None and abs(corr[i, worst]) > CORR_LIMIT:
                why[nme] = (f"correlated {corr[i, worst]:+.4f} with {names[worst]}: this run "
                            "cannot tell them apart")
    return FitResult(
        names=names, start={n: float(getattr(ev.base, n)) for n in names},
        estimate={n: float(v) for n, v in zip(names, est)},
        std={n: float(v) for n, v in zip(names, std)},
        ci95={n: (float(v - 1.96 * s), float(v + 1.96 * s)) for n, v, s in zip(names, est, std)},
        not_identifiable=why, correlation=corr, rms_before=rms_before, rms_after=rms_after,
        sensitivity={}, hops=len(ev.segments), samples=m // 2, evaluations=calls,
        segments=list(ev.segments), x0=sol.x[ng:].reshape(-1, 4), correlation_time=tau)


def _sensitivity(theta: np.ndarray, ev: Evaluator, channel_rms,
                 many) -> dict[str, tuple[float, float]]:
    """RMS change of the replayed z and p [m] when each parameter grows by 10 % (or by 0.1 of
    its unit where it is zero), the hops' initial states held (``many``: the residual vectors
    of a list of vectors)."""
    thetas = [theta]
    for i in range(len(ev.names)):
        th = theta.copy()
        th[i] += 0.1 * abs(th[i]) if abs(th[i]) > 1e-6 else 0.1
        thetas.append(th)
    res = many(thetas)
    return {nme: channel_rms(r - res[0]) for nme, r in zip(ev.names, res[1:])}


def identified_params(base: HopperParams, fit: FitResult) -> HopperParams:
    return base.replace(**fit.estimate)
