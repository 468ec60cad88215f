"""Model parameters of the McGill hopper (Rad, Gregorio, Buehler 1993, Table 1).

All values are SI. Derived quantities (``r``, ``alpha``, ``mu``, ...) are computed, never taken
from the paper's Table 1 where it is wrong: Table 1 prints ``alpha = 0.34 kg m``, which is
``J / r``; the definition ``alpha = J / r**2 + m_n`` gives about 426 kg (reading notes, erratum 1).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

G = 9.81  # m/s^2


class ParameterError(ValueError):
    """A model parameter is outside its allowed range; the message names it and the range."""


def _check(name: str, value: float, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ParameterError(f"{name} = {value!r}: must be a finite number")
    lo_ok = lo is None or (value > lo if lo_open else value >= lo)
    hi_ok = hi is None or (value < hi if hi_open else value <= hi)
    if not (lo_ok and hi_ok):
        left = "-inf" if lo is None else f"{lo:g}"
        right = "inf" if hi is None else f"{hi:g}"
        bracket = ("(" if lo_open or lo is None else "[") + f"{left}, {right}" + (
            ")" if hi_open or hi is None else "]")
        raise ParameterError(f"{name} = {value!r}: allowed range is {bracket}")


@dataclass(frozen=True)
class HopperParams:
    """Physical parameters of robot, actuator and ground. Defaults: Table 1 unless noted."""

    m_b: float = 9.5          # kg, upper leg (body) mass incl. 5 kg of bar bells (Table 1)
    m_n: float = 0.25         # kg, ball nut mass (Table 1)
    m_t: float = 0.5          # kg, toe / unsprung mass (Table 1)
    k: float = 4000.0         # N/m, leg spring constant kappa (Table 1)
    F_p: float = 5.0          # N, leg dry friction, stance only (Table 1)
    F_z: float = 1.5          # N, planarizer dry friction, always (Table 1)
    F_a: float = 0.0          # N, ball screw (nut) dry friction, F_n in the text (Table 1)
    c: float = 5.5            # N s/m, spring viscous friction (Table 1)
    tau_hat: float = 1.78     # N m, stall torque (Table 1)
    omega_hat_rpm: float = 2800.0  # rpm, no-load speed (Table 1)
    eta: float = 0.95         # ball screw efficiency (Table 1)
    s0: float = 0.608         # m, spring rest length (Table 1)
    l0: float = 0.595         # m, maximum leg length (Table 1)
    J: float = 2.7e-4         # kg m^2, motor + screw inertia (Table 1)
    lead: float = 0.005       # m/rev, ball screw lead (Section 2: 5 mm/rev)
    p_min: float = 0.0        # m, nut end stop (actuator rest length); assumption (docs/model.md)
    g: float = G              # m/s^2

    def __post_init__(self) -> None:
        for name in ("m_b", "m_n", "m_t", "k", "tau_hat", "omega_hat_rpm", "s0", "l0", "J",
                     "lead", "g"):
            _check(name, getattr(self, name), 0.0, None, lo_open=True)
        for name in ("F_p", "F_z", "F_a", "c"):
            _check(name, getattr(self, name), 0.0, None)
        _check("eta", self.eta, 0.0, 1.0, lo_open=True)
        _check("l0", self.l0, 0.0, self.s0, lo_open=True, hi_open=True)
        _check("p_min", self.p_min, -(self.s0 - self.l0), self.l0, hi_open=True)

    # Derived quantities -------------------------------------------------------------------
    @property
    def r(self) -> float:
        """Screw ratio p / theta [m/rad]."""
        return self.lead / (2.0 * math.pi)

    @property
    def alpha(self) -> float:
        """Reflected actuator mass J / r^2 + m_n [kg] (erratum 1: not 0.34)."""
        return self.J / self.r ** 2 + self.m_n

    @property
    def m_bn(self) -> float:
        return self.m_b + self.m_n

    @property
    def m_bnt(self) -> float:
        return self.m_b + self.m_n + self.m_t

    @property
    def mu(self) -> float:
        """Toe mass fraction m_t / m_bnt (Table 1: 0.05)."""
        return self.m_t / self.m_bnt

    @property
    def omega_hat(self) -> float:
        """No-load speed [rad/s]."""
        return self.omega_hat_rpm * 2.0 * math.pi / 60.0

    # I/O ----------------------------------------------------------------------------------
    def replace(self, **changes: float) -> HopperParams:
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> HopperParams:
        """Build from a mapping; unknown keys are an error naming them."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ParameterError(f"unknown model parameter(s): {', '.join(unknown)}; "
                                 f"known: {', '.join(sorted(names))}")
        converted: dict[str, float] = {}
        for key, value in values.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{key} = {value!r}: must be a finite number")
            converted[key] = float(value)
        return cls(**converted)


MODEL_KEYS = frozenset(f.name for f in fields(HopperParams))


def load_yaml_section(path: str | Path, node: str) -> dict[str, Any]:
    """Read the ``ros__parameters`` of ``node`` from a ROS 2 parameter YAML file.

    A flat mapping (no node sections) is returned as it is, so a plain YAML of model parameters
    also works.
    """
    import yaml

    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh) or {}
    if not isinstance(data, dict):
        raise ParameterError(f"{path}: expected a mapping at the top level")
    sections = [k for k, v in data.items() if isinstance(v, dict) and "ros__parameters" in v]
    if not sections:
        return dict(data)
    merged: dict[str, Any] = {}
    for key in ("/**", "**", node, "/" + node):  # wildcard first, the node's own section wins
        if key in data:
            merged.update(data[key]["ros__parameters"])
    return merged


def params_from_yaml(path: str | Path, node: str = "plant") -> HopperParams:
    """Model parameters from a YAML file (keys of :class:`HopperParams`, other keys ignored)."""
    section = load_yaml_section(path, node)
    return HopperParams.from_mapping({k: v for k, v in section.items() if k in MODEL_KEYS})
