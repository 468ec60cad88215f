"""Exact event-driven integration of the hopper's piecewise-affine hybrid dynamics.

With the commanded torque an affine function of the state (a held command, or the paper's laws:
``taubar (1 - omega/omega_hat)`` in stance, PD in flight), every ingredient of the model is affine
inside a *mode*: contact phase, the direction (or sticking) of each dry friction, the nut against
its end stop or not, and which piece of the eq. 3 torque limit is active. In a mode the augmented
state ``y = [z, zdot, p, pdot, 1, u]`` (``u`` a held torque command) obeys ``ydot = A y``, so
``y(t) = expm(A t) y(0)`` exactly. Mode boundaries are zero crossings of affine guards ``G y``;
they are located on the exact solution and the reset maps of :mod:`hopper_sim.model` are
applied there; the energy ledger integrates the power terms exactly over each piece.

:class:`HybridSimulator` is one run on the compiled engine (:mod:`hopper_sim._engine`), the
same code that :func:`hopper_sim.batch.simulate_batch` runs for many sets at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hopper_sim import _engine as eng
from hopper_sim import model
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


PIECES = ("law", "hi_flat", "hi_slope", "lo_flat", "lo_slope")  # of the eq. 3 limit
EVENT_BUFFER = 256  # event rows per engine call (a long advance takes several calls)


def param_vector(p: HopperParams) -> np.ndarray:
    """The engine's parameter vector (:data:`hopper_sim._engine.PARAM_NAMES`)."""
    return np.array([p.k, p.c, p.g, p.s0, p.l0, p.m_bn, p.m_bnt, p.m_n, p.alpha, p.eta, p.r,
                     p.tau_hat, p.omega_hat, p.F_p + p.F_z, p.F_z, p.F_a, p.p_min])


def law_array(law: TorqueLaw) -> np.ndarray:
    """The engine's law rows: [flight, stance] over the augmented state."""
    return np.array([law.flight, law.stance], dtype=float)


class HybridSimulator:
    """Exact simulator of the hopper; advance it with :meth:`advance`.

    Parameters
    ----------
    params : HopperParams
    law : TorqueLaw
        Commanded torque as an affine function of the state; the motor limits of eq. 3 are
        applied on top, continuously in time.
    """

    max_step = 0.01  # s; grid step (bounds grazing between grid points and the series length)

    def __init__(self, params: HopperParams, law: TorqueLaw | None = None) -> None:
        _load_engine()
        self.law = law if law is not None else TorqueLaw.held()
        self._law = law_array(self.law)
        self.set_params(params)
        self._ev = np.zeros((EVENT_BUFFER, eng.EV_COLS))
        self._led = np.zeros(len(eng.LEDGER_NAMES))
        self._initial_energy = 0.0
        self.t = 0.0
        self.y = np.zeros(NY)
        self.phase = Phase.FLIGHT
        self.events: list[Event] = []
        self.hops = 0
        self.stance_motor_work = 0.0  # J, motor work accumulated during stance phases

    def set_params(self, params: HopperParams) -> None:
        """Another robot from here on (the state stays; its modes are built anew)."""
        self.params = params
        self._prm = param_vector(params)
        self._pv = eng.pieces(self._prm, self._law)
        self._store = eng.new_store(True)
        self._m = -1  # the current mode's index in the store (-1: to be selected)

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
        self._led[:] = 0.0
        self._initial_energy = self.energy()
        self._m = -1
        self._mode()

    def set_input(self, u: float) -> None:
        """Hold the torque command ``u`` [Nm] (used by :meth:`TorqueLaw.held`)."""
        if not math.isfinite(u):
            raise ModelError(f"torque command {u} is not finite")
        self.y[U] = u
        self._m = -1

    # -- observation ----------------------------------------------------------------------------
    @property
    def state(self) -> State:
        return State(*self.y[:4].tolist())

    @property
    def ledger(self) -> Ledger:
        """Energy flows since the last reset."""
        return Ledger(**dict(zip(eng.LEDGER_NAMES, self._led.tolist(), strict=True)),
                      initial_energy=self._initial_energy)

    def energy(self) -> float:
        return model.total_energy(self.state, self.phase, self.params)

    def applied_torque(self) -> float:
        return float(self._store[5][self._mode()] @ self.y)

    def commanded_torque(self) -> float:
        return float(self.law.vector(self.phase) @ self.y)

    @property
    def mode_key(self) -> tuple:
        """(phase, z friction, p friction or stop, torque piece) of the current mode."""
        phase, cz, cp, piece = self._store[12][self._mode()].tolist()
        return Phase(phase), cz, cp, PIECES[piece]

    def _mode(self) -> int:
        if self._m < 0:
            self._m = self._check(eng.select_built(self._store, self._prm, self._law, self._pv,
                                                   int(self.phase), self.y, self.max_step))
        return self._m

    def _check(self, m: int, status: int = 0) -> int:
        if m < 0 or status not in (0, 4):
            code = status if status else (3 if m == -1 else 2)
            raise ModelError(f"{eng.STATUS[code]} at t = {self.t:.9f} s")
        return m

    # -- propagation ----------------------------------------------------------------------------
    def advance(self, duration: float) -> list[Event]:
        """Integrate exactly for ``duration`` seconds; returns the events on the way."""
        if duration < 0 or not math.isfinite(duration):
            raise ModelError(f"cannot advance by {duration} s")
        new_events: list[Event] = []
        t_end = self.t + duration
        while True:
            status, t, phase, m, n_ev, hops, work = eng.run(
                self._store, self._prm, self._law, self._pv, self.y, self.t, int(self.phase),
                self._m, t_end, self.max_step, self._ev, self._led, self.stance_motor_work,
                True, True)
            self.t, self.phase, self._m = t, Phase(phase), m
            self.hops += hops
            self.stance_motor_work = work
            for row in self._ev[:n_ev].tolist():
                new_events.append(Event(row[0], eng.EVENT_NAMES[int(row[1])], State(*row[7:11]),
                                        State(*row[2:6]), row[6]))
            if status == eng.S_BUILD:  # a mode to build first (the engine's lean part cannot)
                if eng.build_pending(self._store, self._prm, self._law, self.max_step) < 0:
                    self._check(-2)
                continue
            self._check(m, status)
            if status == 0:
                break
        self.t = t_end
        self.events.extend(new_events)
        return new_events


_loaded = False


def _load_engine() -> None:
    """Every single-run entry point of the engine compiled or loaded from numba's cache, once
    per process, before its first simulator runs: an entry point loads on its first call, and
    the first mode built in a run (at the first touchdown) loaded ``build_pending`` then, a
    stall of 40-100 ms in the middle of a realtime loop (the emulated board's, the realtime
    plant's) or of the height law's first prediction."""
    if not _loaded:
        warm_up()


def warm_up() -> None:
    """Compile the engine's single-run entry points, or load them from numba's cache beside the
    installed module (the set-up compiles them after a build, so that no node compiles them at
    its start; the first simulator of a process loads them, :func:`_load_engine`)."""
    global _loaded
    _loaded = True
    prm = HopperParams()
    for law in (TorqueLaw.held(), TorqueLaw.paper(prm, 1.2, 80.0, 10.0)):
        sim = HybridSimulator(prm, law)
        sim.reset(State(0.7, 0.0, prm.p_min, 0.0))
        sim.set_input(0.5)
        sim.applied_torque()
        sim.advance(0.6)


__all__ = ["LOCK", "NY", "PIECES", "STOP", "STUCK", "Event", "HybridSimulator", "Ledger",
           "TorqueLaw", "initial_phase", "law_array", "param_vector", "warm_up"]
