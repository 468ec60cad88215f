"""The hopper's hybrid dynamics: phases, vector fields, guards, reset maps, limits, energy.

Derived from the paper's Lagrangians (Section 3) with generalized coordinates q = (z, p):

* stance  T = J (pdot/r)^2 / 2 + m_b zdot^2 / 2 + m_n (zdot - pdot)^2 / 2,
          V = m_b g z + m_n g (z - p) + k (s0 - z + p)^2 / 2
* flight  T = J (pdot/r)^2 / 2 + m_bt zdot^2 / 2 + m_n (zdot - pdot)^2 / 2,
          V = m_bt g (z - l0) + m_n g (z - p) + k (s0 - l0 + p)^2 / 2

so that ``M qddot = h(x, tau) - f`` with the mass matrix ``M = [[m_x, -m_n], [-m_n, alpha]]``
(m_x = m_bn in stance, m_bnt in flight), the smooth generalized forces ``h`` and the dry friction
``f``. The toe's potential energy is measured from the ground (toe at z - l0 in flight), which
differs from the paper's ``m_bt g z`` by a constant and keeps the energy continuous at touchdown.

This module has no ROS and no integrator; :mod:`hopper_sim.hybrid` integrates it exactly.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from hopper_sim.params import HopperParams


class Phase(IntEnum):
    """Contact phase; values match ``hopper_msgs/HopperState`` constants."""

    FLIGHT = 0
    STANCE = 1


class State(NamedTuple):
    """Continuous state ``x = [z, zdot, p, pdot]`` (m, m/s, m, m/s)."""

    z: float
    zdot: float
    p: float
    pdot: float

    def to_array(self) -> np.ndarray:
        return np.array(self, dtype=float)

    @classmethod
    def from_array(cls, x: np.ndarray | list[float]) -> State:
        return cls(float(x[0]), float(x[1]), float(x[2]), float(x[3]))


class ModelError(ValueError):
    """An impossible state or request for the model (e.g. a drop below the leg length)."""


# Guards (signed scalars whose zero crossings are events) ---------------------------------------
def leg_extension(x: State, params: HopperParams) -> float:
    """z - l0 [m]: positive in flight, negative in stance; touchdown and liftoff at zero."""
    return x.z - params.l0


def vertical_velocity(x: State) -> float:
    """zdot [m/s]: zero at apex (flight) and at maximum compression (stance)."""
    return x.zdot


# Reset maps ------------------------------------------------------------------------------------
def touchdown(x: State) -> State:
    """Toe hits the ground: body and nut keep their velocities, the toe's energy is lost."""
    return x


def touchdown_loss(x: State, params: HopperParams) -> float:
    """Kinetic energy of the toe dissipated at touchdown, m_t zdot^2 / 2 [J] (= mu E_kin)."""
    return 0.5 * params.m_t * x.zdot ** 2


def liftoff(x: State, params: HopperParams, nut_locked: bool = False) -> State:
    """Lower leg hits its stop and takes the toe along: full momentum balance over (z, p).

    The stop impulse does no virtual work on p, so the p-momentum ``alpha pdot - m_n zdot`` is
    kept, as is the total vertical momentum; this gives
    ``zdot+ = (m_bn - m_n^2/alpha) / (m_bnt - m_n^2/alpha) zdot-``, which is the paper's
    ``(1 - mu) zdot-`` when ``m_n^2/alpha`` is negligible (here 1.5e-4 kg against 9.75 kg).
    """
    if nut_locked:  # nut held on its end stop moves with the body: exactly (1 - mu)
        return State(x.z, params.m_bn / params.m_bnt * x.zdot, x.p, 0.0)
    a = params.alpha
    ratio = (params.m_bn - params.m_n ** 2 / a) / (params.m_bnt - params.m_n ** 2 / a)
    zdot = ratio * x.zdot
    pdot = x.pdot + params.m_n / a * (zdot - x.zdot)
    return State(x.z, zdot, x.p, pdot)


def stop_impact(x: State, phase: Phase, params: HopperParams) -> State:
    """Nut hits its end stop at p_min: pdot -> 0, vertical momentum through m_n kept."""
    m_x = params.m_bn if phase == Phase.STANCE else params.m_bnt
    return State(x.z, x.zdot - params.m_n / m_x * x.pdot, x.p, 0.0)


# Motor limits (eq. 3) --------------------------------------------------------------------------
def torque_limits(omega: float, params: HopperParams) -> tuple[float, float]:
    """Lowest and highest torque [Nm] the motor can deliver at speed ``omega`` [rad/s]."""
    th, wh = params.tau_hat, params.omega_hat
    hi = th * min(1.0, 1.0 - omega / wh)
    lo = -th * min(1.0, 1.0 + omega / wh)
    return lo, hi


def saturate(tau: float, omega: float, params: HopperParams) -> float:
    """Commanded torque limited to eq. 3 (a non-finite command gives zero)."""
    if not math.isfinite(tau):
        return 0.0
    lo, hi = torque_limits(omega, params)
    return min(max(tau, lo), hi)


# Vector field ----------------------------------------------------------------------------------
def mass_matrix(phase: Phase, params: HopperParams) -> np.ndarray:
    m_x = params.m_bn if phase == Phase.STANCE else params.m_bnt
    return np.array([[m_x, -params.m_n], [-params.m_n, params.alpha]])


def spring_force(x: State, phase: Phase, params: HopperParams) -> float:
    """Force in the leg spring and its damper [N], positive in compression."""
    if phase == Phase.STANCE:
        return params.k * (params.s0 - x.z + x.p) + params.c * (x.pdot - x.zdot)
    return params.k * (params.s0 - params.l0 + x.p) + params.c * x.pdot


def smooth_forces(x: State, tau: float, phase: Phase, params: HopperParams) -> np.ndarray:
    """Generalized forces ``h`` (gravity, spring, damper, motor) without dry friction [N]."""
    f_s = spring_force(x, phase, params)
    g = params.g
    if phase == Phase.STANCE:
        h_z = -params.m_bn * g + f_s
    else:
        h_z = -params.m_bnt * g
    h_p = params.m_n * g + params.eta * tau / params.r - f_s
    return np.array([h_z, h_p])


def friction_magnitudes(phase: Phase, params: HopperParams) -> tuple[float, float]:
    """Coulomb friction levels on (z, p) [N]: F_p + F_z on z in stance, F_z in flight."""
    f_z = params.F_p + params.F_z if phase == Phase.STANCE else params.F_z
    return f_z, params.F_a


def derivative(x: State, tau: float, phase: Phase, params: HopperParams,
               signs: tuple[float, float] | None = None) -> np.ndarray:
    """Time derivative of ``x`` while both coordinates slide.

    ``signs`` are the directions of the dry friction (default ``sgn(zdot), sgn(pdot)``); the
    friction force on coordinate i is ``F_i * signs[i]``, opposing the motion. Sticking is the
    integrator's business (:mod:`hopper_sim.hybrid`), not this function's.
    """
    if signs is None:
        signs = (float(np.sign(x.zdot)), float(np.sign(x.pdot)))
    f_z, f_p = friction_magnitudes(phase, params)
    rhs = smooth_forces(x, tau, phase, params) - np.array([f_z * signs[0], f_p * signs[1]])
    zdd, pdd = np.linalg.solve(mass_matrix(phase, params), rhs)
    return np.array([x.zdot, zdd, x.pdot, pdd])


# Energy ----------------------------------------------------------------------------------------
def kinetic_energy(x: State, phase: Phase, params: HopperParams) -> float:
    m_x = params.m_b if phase == Phase.STANCE else params.m_b + params.m_t
    return 0.5 * (params.J * (x.pdot / params.r) ** 2 + m_x * x.zdot ** 2
                  + params.m_n * (x.zdot - x.pdot) ** 2)


def potential_energy(x: State, phase: Phase, params: HopperParams) -> float:
    """Gravity (toe measured from the ground) plus spring energy [J]."""
    return gravitational_energy(x, phase, params) + spring_energy(x, phase, params)


def gravitational_energy(x: State, phase: Phase, params: HopperParams) -> float:
    g = params.g
    e = params.m_b * g * x.z + params.m_n * g * (x.z - x.p)
    if phase == Phase.FLIGHT:
        e += params.m_t * g * (x.z - params.l0)
    return e


def spring_energy(x: State, phase: Phase, params: HopperParams) -> float:
    if phase == Phase.STANCE:
        return 0.5 * params.k * (params.s0 - x.z + x.p) ** 2
    return 0.5 * params.k * (params.s0 - params.l0 + x.p) ** 2


def total_energy(x: State, phase: Phase, params: HopperParams) -> float:
    return kinetic_energy(x, phase, params) + potential_energy(x, phase, params)
