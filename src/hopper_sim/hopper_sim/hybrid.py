"""Exact event-driven integration of the hopper's piecewise-affine hybrid dynamics.

With the commanded torque an affine function of the state (a held command, or the paper's laws:
``taubar (1 - omega/omega_hat)`` in stance, PD in flight), every ingredient of the model is affine
inside a *mode*: contact phase, the direction (or sticking) of each dry friction, the nut against
its end stop or not, and which piece of the eq. 3 torque limit is active. In a mode the augmented
state ``y = [z, zdot, p, pdot, 1, u]`` (``u`` a held torque command) obeys ``ydot = A y``, so
``y(t) = expm(A t) y(0)`` exactly. Mode boundaries are zero crossings of affine guards ``G y``;
they are bracketed on the step grid (with a check for grazing between grid points), located by
Brent's method on the exact solution, and the reset maps of :mod:`hopper_sim.model` are applied
there. The energy ledger integrates the power terms exactly over each piece (Van Loan's method).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from hopper_sim import model
from hopper_sim._kernel import advance_mode
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams

# Indices into the augmented state.
Z, ZD, P, PD, ONE, U = range(6)
NY = 6
STOP = 2  # p-coordinate mode: nut held at its end stop
LOCK = 3  # z-coordinate mode in stance: leg fully extended on its stop, toe on the ground
STUCK = 0
V_LOCK = 0.01  # m/s; a liftoff slower than this (a hop under 5 um) ends the Zeno run of
# ever smaller hops: the body comes to rest on the leg stop (LOCK) instead
EVENT_TOL_T = 1e-13  # s, Brent's tolerance on event times
_NEAR_ZERO = 1e-12  # guard units; below this a guard is at its zero
_NEAR_T = 1e-10  # s; a guard this close in time to its zero is at its zero
_ZENO_LIMIT = 200  # events at one instant before we call it a model failure


def _e(i: int) -> np.ndarray:
    v = np.zeros(NY)
    v[i] = 1.0
    return v


class TorqueLaw(NamedTuple):
    """Commanded torque ``tau = law[phase] @ y`` as 6-vectors over ``[z, zd, p, pd, 1, u]``."""

    flight: tuple[float, ...]
    stance: tuple[float, ...]

    @classmethod
    def held(cls) -> TorqueLaw:
        """Zero-order hold: the torque is the held input ``u``."""
        v = tuple(_e(U))
        return cls(v, v)

    @classmethod
    def paper(cls, params: HopperParams, taubar: float, kp: float, kd: float,
              p_ref: float = 0.0) -> TorqueLaw:
        """Stance ``taubar (1 - omega/omega_hat)``; flight PD ``-kp (p - p_ref) - kd pdot``."""
        stance = np.zeros(NY)
        stance[ONE] = taubar
        stance[PD] = -taubar / (params.omega_hat * params.r)
        flight = np.zeros(NY)
        flight[P] = -kp
        flight[PD] = -kd
        flight[ONE] = kp * p_ref
        return cls(tuple(flight), tuple(stance))

    def vector(self, phase: Phase) -> np.ndarray:
        return np.asarray(self.stance if phase == Phase.STANCE else self.flight)


@dataclass
class Ledger:
    """Energy flows [J] since the last reset; ``balance`` is zero up to rounding."""

    motor_work: float = 0.0        # integral of tau * omega (motor shaft)
    screw_loss: float = 0.0        # (1 - eta) * motor work (negative while back-driven)
    damping_loss: float = 0.0      # integral of c * (spring rate)^2
    friction_loss: float = 0.0     # dry friction on z and p
    touchdown_loss: float = 0.0    # toe kinetic energy at touchdown
    liftoff_loss: float = 0.0      # momentum sharing with the toe at liftoff
    stop_loss: float = 0.0         # nut hitting its end stop
    lock_loss: float = 0.0         # body stopped at full extension (limit of vanishing hops)
    initial_energy: float = 0.0

    def losses(self) -> float:
        return (self.screw_loss + self.damping_loss + self.friction_loss + self.touchdown_loss
                + self.liftoff_loss + self.stop_loss + self.lock_loss)

    def balance(self, energy_now: float) -> float:
        """E(now) - E(0) - (motor work - losses) [J]."""
        return energy_now - self.initial_energy - (self.motor_work - self.losses())


class Event(NamedTuple):
    t: float
    kind: str  # touchdown, liftoff, apex, bottom, stick_z, slip_z, stick_p, slip_p, stop, ...
    before: State
    after: State
    stance_work: float = math.nan  # J, stance motor work up to this instant (the ledger's
    # total after an ``advance`` also holds what came after the event in the same call)


@dataclass
class _Mode:
    key: tuple
    A: np.ndarray
    guards: np.ndarray            # (n, 6)
    guard_kinds: tuple[str, ...]
    torque: np.ndarray            # applied torque piece, tau = torque @ y
    hold_z: np.ndarray | None     # required holding force on z (stuck), as a row
    hold_p: np.ndarray | None
    q_motor: np.ndarray
    q_damp: np.ndarray
    phi_cache: dict = field(default_factory=dict)
    series: np.ndarray | None = None        # stacked A^k / k!, k = 0..K
    guard_series: np.ndarray | None = None  # stacked G A^k / k!
    order: int = 0


def initial_phase(x: State, params: HopperParams, phase: Phase | None = None) -> Phase:
    """Check a starting state (finite, consistent with its phase, above the nut's stop) and
    return its phase: by default flight above l0, stance at or below."""
    if not all(math.isfinite(v) for v in x):
        raise ModelError(f"initial state {x} is not finite")
    if phase is None:
        phase = Phase.FLIGHT if x.z > params.l0 else Phase.STANCE
    if phase == Phase.FLIGHT and x.z < params.l0:
        raise ModelError(f"z = {x.z} m in flight is below the leg length l0 = {params.l0} m")
    if phase == Phase.STANCE and x.z > params.l0:
        raise ModelError(f"z = {x.z} m in stance is above the leg length l0 = {params.l0} m")
    if x.p < params.p_min:
        raise ModelError(f"p = {x.p} m is below the nut's end stop p_min = {params.p_min} m")
    return phase


class HybridSimulator:
    """Exact simulator of the hopper; advance it with :meth:`advance`.

    Parameters
    ----------
    params : HopperParams
    law : TorqueLaw
        Commanded torque as an affine function of the state; the motor limits of eq. 3 are
        applied on top, continuously in time.
    """

    def __init__(self, params: HopperParams, law: TorqueLaw | None = None) -> None:
        self.params = params
        self.law = law if law is not None else TorqueLaw.held()
        self._modes: dict[tuple, _Mode] = {}
        self._piece_mats: dict[Phase, np.ndarray] = {}
        self._friction = {ph: model.friction_magnitudes(ph, params) for ph in Phase}
        th, wh, r = params.tau_hat, params.omega_hat, params.r
        slope = _e(PD) * (-th / (wh * r))
        self._limit_pieces = {
            "hi_flat": th * _e(ONE), "hi_slope": th * _e(ONE) + slope,
            "lo_flat": -th * _e(ONE), "lo_slope": -th * _e(ONE) + slope,
        }
        self.t = 0.0
        self.y = np.zeros(NY)
        self.phase = Phase.FLIGHT
        self.events: list[Event] = []
        self.ledger = Ledger()
        self.hops = 0
        self.stance_motor_work = 0.0  # J, motor work accumulated during stance phases
        self._mode: _Mode | None = None

    # -- set-up ---------------------------------------------------------------------------------
    def reset(self, x: State, phase: Phase | None = None, t: float = 0.0) -> None:
        """Start at state ``x``; the phase defaults to flight above l0, stance at or below."""
        phase = initial_phase(x, self.params, phase)
        self.t = t
        self.y = np.array([x.z, x.zdot, x.p, x.pdot, 1.0, self.y[U]])
        self.phase = phase
        self.events = []
        self.hops = 0
        self.stance_motor_work = 0.0
        self.ledger = Ledger(initial_energy=self.energy())
        self._mode = self._select_mode()

    def set_input(self, u: float) -> None:
        """Hold the torque command ``u`` [Nm] (used by :meth:`TorqueLaw.held`)."""
        if not math.isfinite(u):
            raise ModelError(f"torque command {u} is not finite")
        self.y[U] = u
        self._mode = self._select_mode()

    # -- observation ----------------------------------------------------------------------------
    @property
    def state(self) -> State:
        return State(*self.y[:4].tolist())

    def energy(self) -> float:
        return model.total_energy(self.state, self.phase, self.params)

    def applied_torque(self) -> float:
        assert self._mode is not None
        return float(self._mode.torque @ self.y)

    def commanded_torque(self) -> float:
        return float(self.law.vector(self.phase) @ self.y)

    @property
    def mode_key(self) -> tuple:
        assert self._mode is not None
        return self._mode.key

    # -- modes ----------------------------------------------------------------------------------
    def _mode_for(self, phase: Phase, cz: int, cp: int, piece: str) -> _Mode:
        key = (phase, cz, cp, piece)
        mode = self._modes.get(key)
        if mode is None:
            mode = self._build_mode(*key)
            self._modes[key] = mode
        return mode

    def _piece_vector(self, phase: Phase, piece: str) -> np.ndarray:
        if piece == "law":
            return self.law.vector(phase)
        return self._limit_pieces[piece]

    def _build_mode(self, phase: Phase, cz: int, cp: int, piece: str) -> _Mode:
        prm = self.params
        tau = self._piece_vector(phase, piece)
        fz_mag, fp_mag = model.friction_magnitudes(phase, prm)
        k, c, g = prm.k, prm.c, prm.g
        if phase == Phase.STANCE:
            f_s = k * prm.s0 * _e(ONE) - k * _e(Z) + k * _e(P) + c * (_e(PD) - _e(ZD))
            h_z = -prm.m_bn * g * _e(ONE) + f_s
            damp_rate = _e(PD) - _e(ZD)
        else:
            f_s = k * (prm.s0 - prm.l0) * _e(ONE) + k * _e(P) + c * _e(PD)
            h_z = -prm.m_bnt * g * _e(ONE)
            damp_rate = _e(PD)
        h_p = prm.m_n * g * _e(ONE) + prm.eta / prm.r * tau - f_s
        if cz in (1, -1):
            h_z = h_z - fz_mag * cz * _e(ONE)
        if cp in (1, -1):
            h_p = h_p - fp_mag * cp * _e(ONE)
        H = np.vstack([h_z, h_p])
        M = model.mass_matrix(phase, prm)
        free = [i for i, s in enumerate((cz, cp)) if s in (1, -1)]  # STUCK, STOP, LOCK: held
        held = [i for i in (0, 1) if i not in free]
        acc = np.zeros((2, NY))
        if free:
            acc[free] = np.linalg.solve(M[np.ix_(free, free)], H[free])
        hold = H - M @ acc  # force the stuck coordinates' friction / stop must supply
        A = np.zeros((NY, NY))
        if 0 in free:
            A[Z, ZD] = 1.0
        if 1 in free:
            A[P, PD] = 1.0
        A[ZD] = acc[0]
        A[PD] = acc[1]
        guards = [_e(Z) - prm.l0 * _e(ONE)] if cz != LOCK else [hold[0]]
        kinds = ["contact"] if cz != LOCK else ["unlock"]
        if cz in (1, -1):  # always: apex and bottom are events even without friction
            guards.append(_e(ZD))
            kinds.append("vel_z")
        if cz == STUCK:
            guards += [hold[0] - fz_mag * _e(ONE), hold[0] + fz_mag * _e(ONE)]
            kinds += ["slip_z", "slip_z"]
        if cp in (1, -1):
            guards.append(_e(P) - prm.p_min * _e(ONE))
            kinds.append("stop")
            if fp_mag > 0:
                guards.append(_e(PD))
                kinds.append("vel_p")
        if cp == STUCK:
            guards += [hold[1] - fp_mag * _e(ONE), hold[1] + fp_mag * _e(ONE)]
            kinds += ["slip_p", "slip_p"]
        if cp == STOP:
            guards.append(hold[1])
            kinds.append("release")
        for other in ("law", *self._limit_pieces):
            if other != piece:
                diff = tau - self._piece_vector(phase, other)
                if np.any(diff):
                    guards.append(diff)
                    kinds.append("torque")
        q_motor = np.outer(tau, _e(PD)) / prm.r
        q_motor = 0.5 * (q_motor + q_motor.T)
        q_damp = c * np.outer(damp_rate, damp_rate)
        return _Mode((phase, cz, cp, piece), A, np.array(guards), tuple(kinds), tau,
                     hold[0] if 0 in held else None, hold[1] if 1 in held else None,
                     q_motor, q_damp)

    _PIECES = ("law", "hi_flat", "hi_slope", "lo_flat", "lo_slope")

    def _applied_piece(self, phase: Phase, y: np.ndarray) -> list[str]:
        """Pieces of clip(law, lo, hi) that give the applied torque at ``y`` (ties: several)."""
        mat = self._piece_mats.get(phase)
        if mat is None:
            mat = np.vstack([self._piece_vector(phase, name) for name in self._PIECES])
            self._piece_mats[phase] = mat
        law, hf, hs, lf, ls = (mat @ y).tolist()
        hi = hf if hf < hs else hs
        lo = lf if lf > ls else ls
        applied = min(max(law, lo), hi)
        tol = 1e-12 * max(1.0, abs(applied))
        names = ["law"] if abs(law - applied) <= tol else []
        if abs(hi - applied) <= tol:
            names += [n for n, v in (("hi_flat", hf), ("hi_slope", hs)) if abs(v - applied) <= tol]
        if abs(lo - applied) <= tol:
            names += [n for n, v in (("lo_flat", lf), ("lo_slope", ls)) if abs(v - applied) <= tol]
        return names

    def _select_mode(self) -> _Mode:
        """The mode that is consistent at the current state (ties resolved by looking ahead)."""
        y, phase, prm = self.y, self.phase, self.params
        fz_mag, fp_mag = self._friction[phase]
        z, zd, p, pd = y[:4].tolist()
        vtol = 1e-12
        if fz_mag == 0:
            cz_opts = [1]
        elif abs(zd) > vtol:
            cz_opts = [1 if zd > 0 else -1]
        else:
            cz_opts = [STUCK, 1, -1]
        if phase == Phase.STANCE and abs(z - prm.l0) <= 1e-12 and zd == 0.0:
            cz_opts = [LOCK, *cz_opts]
        if abs(p - prm.p_min) <= 1e-12 and pd <= vtol:
            cp_opts = [STOP, 1]
        elif fp_mag == 0:
            cp_opts = [1]
        elif abs(pd) > vtol:
            cp_opts = [1 if pd > 0 else -1]
        else:
            cp_opts = [STUCK, 1, -1]
        pieces = self._applied_piece(phase, y)
        if len(cz_opts) == 1 and len(cp_opts) == 1 and len(pieces) == 1:
            return self._mode_for(phase, cz_opts[0], cp_opts[0], pieces[0])  # no choice to make
        first = None
        for cz in cz_opts:
            for cp in cp_opts:
                for piece in pieces:
                    mode = self._mode_for(phase, cz, cp, piece)
                    if first is None:
                        first = mode
                    if self._consistent(mode, y, fz_mag, fp_mag):
                        return mode
        assert first is not None
        return first

    def _consistent(self, mode: _Mode, y: np.ndarray, fz_mag: float, fp_mag: float) -> bool:
        phase, cz, cp, piece = mode.key
        ydot = mode.A @ y
        tol = 1e-9
        if cz == LOCK:
            assert mode.hold_z is not None
            if mode.hold_z @ y < -tol:  # the leg's stop can only pull the body down
                return False
        elif cz == STUCK:
            assert mode.hold_z is not None
            if abs(mode.hold_z @ y) > fz_mag + tol:
                return False
        elif fz_mag > 0 and abs(y[ZD]) <= 1e-12 and ydot[ZD] * cz <= 0:
            return False
        if cp == STOP:
            assert mode.hold_p is not None
            if mode.hold_p @ y > tol:  # the stop can only push the nut towards +p
                return False
        elif cp == STUCK:
            assert mode.hold_p is not None
            if abs(mode.hold_p @ y) > fp_mag + tol:
                return False
        elif abs(y[PD]) <= 1e-12 and (fp_mag > 0 or abs(y[P] - self.params.p_min) <= 1e-12):
            if ydot[PD] * cp <= 0:
                return False
        # the torque piece must stay the applied one a moment later (only asked on a tie)
        if len(self._applied_piece(phase, y)) == 1:
            return True
        return piece in self._applied_piece(phase, y + 1e-6 * ydot)

    # -- propagation ----------------------------------------------------------------------------
    def _step_data(self, mode: _Mode, h: float) -> tuple[np.ndarray, np.ndarray, int]:
        """Cached per (mode, h): one stacked matrix giving y(h), guards and their rates at both
        ends from a single product, and the Van Loan matrices of the two power integrals."""
        hit = mode.phi_cache.get(h)
        if hit is not None:
            return hit
        phi = expm(mode.A * h)
        G = mode.guards
        big = np.vstack([phi, G, G @ phi, G @ mode.A, G @ mode.A @ phi])
        w = []
        for q in (mode.q_motor, mode.q_damp):
            blk = np.zeros((2 * NY, 2 * NY))
            blk[:NY, :NY] = -mode.A.T
            blk[:NY, NY:] = q
            blk[NY:, NY:] = mode.A
            e = expm(blk * h)
            w.append(e[NY:, NY:].T @ e[:NY, NY:])
        data = (big, np.vstack(w), len(G))
        if len(mode.phi_cache) < 16:
            mode.phi_cache[h] = data
        return data

    def _prepare_series(self, mode: _Mode) -> None:
        """Stack A^k / k! up to the order where the series is exact to rounding on max_step."""
        terms = [np.eye(NY)]
        for k in range(1, 120):
            terms.append(mode.A @ terms[-1] / k)
            if np.abs(terms[-1]).sum(axis=1).max() * self.max_step ** k < 1e-18:
                break
        else:
            raise ModelError(f"mode {mode.key} is too stiff for a {self.max_step} s step")
        mode.series = np.vstack(terms)
        mode.guard_series = np.vstack([mode.guards @ t for t in terms])
        mode.order = len(terms)

    def _book(self, mode: _Mode, y0: np.ndarray, y1: np.ndarray, work: float,
              damp: float) -> None:
        led = self.ledger
        led.motor_work += work
        led.screw_loss += (1.0 - self.params.eta) * work
        led.damping_loss += damp
        phase, cz, cp, _ = mode.key
        fz_mag, fp_mag = self._friction[phase]
        if cz in (1, -1):
            led.friction_loss += fz_mag * cz * float(y1[Z] - y0[Z])
        if cp in (1, -1):
            led.friction_loss += fp_mag * cp * float(y1[P] - y0[P])
        if phase == Phase.STANCE:
            self.stance_motor_work += work

    max_step = 0.01  # s; grid step (bounds grazing between grid points and the series length)

    def advance(self, duration: float) -> list[Event]:
        """Integrate exactly for ``duration`` seconds; returns the events on the way."""
        if duration < 0 or not math.isfinite(duration):
            raise ModelError(f"cannot advance by {duration} s")
        new_events: list[Event] = []
        t_end = self.t + duration
        if duration <= self.max_step:
            self._advance_piece(duration, new_events)
        else:
            self._advance_long(t_end, new_events)
        self.t = t_end
        self.events.extend(new_events)
        return new_events

    SEGMENT_STEPS = 48  # grid steps of max_step in one precomputed segment table

    def _segment_table(self, mode: _Mode) -> tuple[np.ndarray, ...]:
        """Per mode: Phi^k, the guards and their rates at every grid point k = 1..N, and the
        cumulative Van Loan matrices of the two power integrals over k steps."""
        tab = mode.phi_cache.get("segment")
        if tab is not None:
            return tab
        h, n_steps, G = self.max_step, self.SEGMENT_STEPS, mode.guards
        big, w, n = self._step_data(mode, h)
        phi = big[:NY]
        powers = [phi]
        for _ in range(n_steps - 1):
            powers.append(phi @ powers[-1])
        P = np.array(powers)  # P[k] = Phi^(k+1)
        GA = G @ mode.A
        GP = np.einsum("ij,kjl->kil", G, P).reshape(n_steps * len(G), NY)
        GAP = np.einsum("ij,kjl->kil", GA, P).reshape(n_steps * len(G), NY)
        w2 = w.reshape(2, NY, NY)
        prev = [np.eye(NY)] + powers[:-1]  # Phi^i for i = 0..N-1
        terms = np.array([[pi.T @ w2[j] @ pi for j in range(2)] for pi in prev])
        C = np.cumsum(terms, axis=0)  # C[k-1]: integral over k full steps, as y0^T C y0
        tab = (P, GP, GAP, GA, C)
        mode.phi_cache["segment"] = tab
        return tab

    def _advance_long(self, t_end: float, out: list[Event]) -> None:
        """Advance to ``t_end`` mode by mode with the compiled kernel: it jumps over runs of grid
        steps in which no guard comes near zero and locates the first event exactly."""
        same_instant = 0
        while True:
            mode = self._mode
            assert mode is not None
            P, GP, GAP, _GA, C = self._segment_table(mode)
            if mode.series is None:
                self._prepare_series(mode)
            assert mode.series is not None and mode.guard_series is not None
            event, t, y, work, damp, hits = advance_mode(
                self.y, self.t, t_end, self.max_step, P, GP, GAP, C, mode.series,
                mode.guard_series, mode.q_motor, mode.q_damp)
            self._book(mode, self.y, y, float(work), float(damp))
            dt = t - self.t
            self.y, self.t = y, t
            if not event:
                return
            same_instant = same_instant + 1 if dt <= 1e-12 else 0
            if same_instant > _ZENO_LIMIT:
                raise ModelError(f"event storm at t = {self.t:.9f} s in mode {mode.key}")
            out.extend(self._handle(mode, hits.nonzero()[0].tolist()))
            self._mode = self._select_mode()

    def _advance_piece(self, h: float, out: list[Event]) -> None:
        """Advance by ``h <= max_step``: one cached product when no guard is near, otherwise the
        compiled kernel with exact event location."""
        mode = self._mode
        assert mode is not None
        y0 = self.y
        big, w, n = self._step_data(mode, h)
        r = big @ y0
        if self._clean(r[NY:].tolist(), n):
            wy = (w @ y0).reshape(2, NY) @ y0
            self._book(mode, y0, r[:NY], float(wy[0]), float(wy[1]))
            self.y = r[:NY]
            self.t += h
            return
        self._advance_long(self.t + h, out)

    @staticmethod
    def _clean(v: list[float], n: int) -> bool:
        """Fast test: no guard starts near zero, crosses, or turns back towards zero."""
        for i in range(n):
            g0, g1, d0, d1 = v[i], v[n + i], v[2 * n + i], v[3 * n + i]
            if abs(g0) <= _NEAR_ZERO + _NEAR_T * abs(d0) or g0 * g1 <= 0 or (
                    g0 * d0 < 0 and g0 * d1 > 0):
                return False
        return True

    def _handle(self, mode: _Mode, which: list[int]) -> list[Event]:
        prm = self.params
        kinds = {mode.guard_kinds[i] for i in which}
        before = self.state
        out: list[Event] = []
        if "contact" in kinds:
            self.y[Z] = prm.l0
            x = self.state
            if self.phase == Phase.FLIGHT and x.zdot < 0:
                self.ledger.touchdown_loss += model.touchdown_loss(x, prm)
                self.phase = Phase.STANCE
                self.hops += 1
                out.append(Event(self.t, "touchdown", before, self.state))
            elif self.phase == Phase.STANCE and 0 < x.zdot < V_LOCK:
                # Zeno limit: hops of vanishing height; the body comes to rest on the leg stop
                e0 = model.kinetic_energy(x, Phase.STANCE, prm)
                pdot = 0.0 if mode.key[2] == STOP else x.pdot - prm.m_n / prm.alpha * x.zdot
                self.y[ZD], self.y[PD] = 0.0, pdot
                self.ledger.lock_loss += e0 - model.kinetic_energy(self.state, Phase.STANCE, prm)
                out.append(Event(self.t, "lock", before, self.state))
            elif self.phase == Phase.STANCE and x.zdot > 0:
                e0 = model.kinetic_energy(x, Phase.STANCE, prm)
                x1 = model.liftoff(x, prm, nut_locked=mode.key[2] == STOP)
                self.y[:4] = x1
                self.phase = Phase.FLIGHT
                self.ledger.liftoff_loss += e0 - model.kinetic_energy(x1, Phase.FLIGHT, prm)
                out.append(Event(self.t, "liftoff", before, self.state))
        if "stop" in kinds and self.y[PD] <= 0:
            self.y[P] = prm.p_min
            x = self.state
            e0 = model.kinetic_energy(x, self.phase, prm)
            x1 = model.stop_impact(x, self.phase, prm)
            self.y[:4] = x1
            self.ledger.stop_loss += e0 - model.kinetic_energy(x1, self.phase, prm)
            out.append(Event(self.t, "stop", before, self.state))
        if "vel_z" in kinds:
            self.y[ZD] = 0.0
            name = "apex" if self.phase == Phase.FLIGHT else "bottom"
            out.append(Event(self.t, name, before, self.state))
        if "vel_p" in kinds:
            self.y[PD] = 0.0
            out.append(Event(self.t, "pdot_zero", before, self.state))
        for kind in kinds - {"contact", "stop", "vel_z", "vel_p"}:
            out.append(Event(self.t, kind, before, self.state))
        return [e._replace(stance_work=self.stance_motor_work) for e in out]
