"""Independent slow integrator of the same model: scipy ``solve_ivp`` (RK45) with events.

It shares only :mod:`hopper_sim.model` (vector field from the mass matrix, resets, limits) with the
exact simulator, not its mode logic or its propagation: the torque limit is applied inside the
right-hand side, friction directions and sticking are tracked here with terminal events. It is the
yardstick of the tests and the baseline of ``bench/bench_simulator.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from hopper_sim import model
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams

TorqueFn = Callable[[State, Phase], float]


@dataclass
class ReferenceResult:
    events: list[tuple[float, str, State]] = field(default_factory=list)
    t: float = 0.0
    x: State = State(0.0, 0.0, 0.0, 0.0)
    phase: Phase = Phase.FLIGHT
    rhs_calls: int = 0


def paper_torque(params: HopperParams, taubar: float, kp: float, kd: float) -> TorqueFn:
    def tau(x: State, phase: Phase) -> float:
        if phase == Phase.STANCE:
            return taubar * (1.0 - x.pdot / params.r / params.omega_hat)
        return -kp * x.p - kd * x.pdot
    return tau


def simulate_reference(params: HopperParams, x0: State, duration: float, torque: TorqueFn,
                       rtol: float = 1e-9, atol: float = 1e-12) -> ReferenceResult:
    """Integrate from ``x0`` for ``duration`` s; returns the event list and the final state."""
    res = ReferenceResult()
    phase = Phase.FLIGHT if x0.z > params.l0 else Phase.STANCE
    x = x0
    t = 0.0
    z_stuck = False
    nut_on_stop = abs(x.p - params.p_min) < 1e-15 and x.pdot <= 0

    def applied(xs: State, ph: Phase) -> float:
        return model.saturate(torque(xs, ph), xs.pdot / params.r, params)

    def accel(xs: State, ph: Phase, sz: float, sp: float) -> tuple[float, float, float, float]:
        """Accelerations with the held coordinates' holding forces (f_z, f_p)."""
        tau = applied(xs, ph)
        h = model.smooth_forces(xs, tau, ph, params)
        fz_mag, fp_mag = model.friction_magnitudes(ph, params)
        mass = model.mass_matrix(ph, params)
        if z_stuck and nut_on_stop:
            return 0.0, 0.0, h[0], h[1]
        if z_stuck:
            pdd = (h[1] - fp_mag * sp) / mass[1, 1]
            return 0.0, pdd, h[0] - mass[0, 1] * pdd, 0.0
        if nut_on_stop:
            zdd = (h[0] - fz_mag * sz) / mass[0, 0]
            return zdd, 0.0, 0.0, h[1] - mass[1, 0] * zdd
        zdd, pdd = np.linalg.solve(mass, h - np.array([fz_mag * sz, fp_mag * sp]))
        return zdd, pdd, 0.0, 0.0

    def settle(xs: State, ph: Phase) -> None:
        """Decide sticking and the nut stop at a state where a velocity is zero."""
        nonlocal z_stuck, nut_on_stop
        fz_mag, _ = model.friction_magnitudes(ph, params)
        sp = float(np.sign(xs.pdot)) or 1.0
        if abs(xs.p - params.p_min) < 1e-12 and xs.pdot <= 0:
            nut_on_stop = True
            z_stuck = xs.zdot == 0.0 and fz_mag > 0
            if z_stuck:
                _, _, fz, fp = accel(xs, ph, 0.0, sp)
                if abs(fz) > fz_mag:
                    z_stuck = False
            _, _, fz, fp = accel(xs, ph, float(np.sign(xs.zdot)) or -1.0, sp)
            if fp > 0:
                nut_on_stop = False
        if xs.zdot == 0.0 and fz_mag > 0:
            z_stuck = True
            _, _, fz, _ = accel(xs, ph, 0.0, sp)
            if abs(fz) > fz_mag:
                z_stuck = False

    def direction_from_rest(xs: State, ph: Phase, i: int) -> float:
        """Direction a coordinate at rest starts to slide in (friction opposing it)."""
        for s in (1.0, -1.0):
            a = accel(xs, ph, s if i == 0 else float(np.sign(xs.zdot)) or 1.0,
                      s if i == 1 else float(np.sign(xs.pdot)) or 1.0)[i]
            if a * s > 0:
                return s
        return 1.0

    settle(x, phase)
    while t < duration - 1e-15:
        sz = float(np.sign(x.zdot)) or direction_from_rest(x, phase, 0)
        sp = float(np.sign(x.pdot)) or direction_from_rest(x, phase, 1)
        ph = phase
        zs, ns = z_stuck, nut_on_stop

        def rhs(_t: float, y: np.ndarray, ph: Phase = ph, sz: float = sz, sp: float = sp
                ) -> np.ndarray:
            res.rhs_calls += 1
            xs = State(*y)
            zdd, pdd, _, _ = accel(xs, ph, sz, sp)
            return np.array([0.0 if zs else y[1], zdd, 0.0 if ns else y[3], pdd])

        def ev_contact(_t: float, y: np.ndarray) -> float:
            return y[0] - params.l0

        def ev_vz(_t: float, y: np.ndarray) -> float:
            return y[1] if not zs else 1.0

        def ev_stop(_t: float, y: np.ndarray) -> float:
            return y[2] - params.p_min if not ns else 1.0

        def ev_release(_t: float, y: np.ndarray, ph: Phase = ph) -> float:
            xs = State(*y)
            _, _, fz, fp = accel(xs, ph, sz, sp)
            fz_mag, _ = model.friction_magnitudes(ph, params)
            g = 1.0
            if zs:
                g = min(g, fz_mag - abs(fz))
            if ns:
                g = min(g, -fp)
            return g

        events = [ev_contact, ev_vz, ev_stop, ev_release]
        for ev in events:
            ev.terminal = True  # type: ignore[attr-defined]
        ev_contact.direction = -1.0 if ph == Phase.FLIGHT else 1.0  # type: ignore[attr-defined]
        ev_vz.direction = -sz  # type: ignore[attr-defined]
        ev_stop.direction = -1.0  # type: ignore[attr-defined]
        ev_release.direction = -1.0  # type: ignore[attr-defined]
        sol = solve_ivp(rhs, (t, duration), np.array(x), method="RK45", rtol=rtol, atol=atol,
                        events=events)
        t = float(sol.t[-1])
        x = State(*sol.y[:, -1])
        if sol.status != 1:
            break
        fired = [i for i, te in enumerate(sol.t_events) if len(te)]
        i = fired[0]
        if i == 0:
            x = State(params.l0, x.zdot, x.p, x.pdot)
            if phase == Phase.FLIGHT:
                phase = Phase.STANCE
                res.events.append((t, "touchdown", x))
            else:
                x = model.liftoff(x, params, nut_locked=nut_on_stop)
                phase = Phase.FLIGHT
                z_stuck = False
                res.events.append((t, "liftoff", x))
        elif i == 1:
            x = State(x.z, 0.0, x.p, x.pdot)
            res.events.append((t, "apex" if phase == Phase.FLIGHT else "bottom", x))
        elif i == 2:
            x = model.stop_impact(State(x.z, x.zdot, params.p_min, x.pdot), phase, params)
            res.events.append((t, "stop", x))
        else:
            _, _, fz, fp = accel(x, phase, sz, sp)
            fz_mag, _ = model.friction_magnitudes(phase, params)
            if z_stuck and abs(fz) >= fz_mag:
                z_stuck = False
                res.events.append((t, "slip_z", x))
            if nut_on_stop and fp >= 0:
                nut_on_stop = False
                res.events.append((t, "release", x))
        settle(x, phase)
    res.t, res.x, res.phase = t, x, phase
    return res
