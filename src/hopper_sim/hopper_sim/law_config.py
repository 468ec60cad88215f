"""The torque laws' configuration (pure; no ROS): one frozen, validated value for every user of
the laws (the controller node, the in-process closed loop, ``./hopper simulate``, sweeps).

The defaults below are the embedded configuration's (``hopper_bringup/config/default.yaml``,
controller section; a test holds the two equal). Every field is checked when the value is built
and a bad one raises :class:`hopper_sim.params.ParameterError` naming the field and its allowed
range; the one bound that depends on the robot (``taubar`` below the stall torque) is checked
by :meth:`LawConfig.check` against its parameters.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hopper_sim.params import HopperParams, ParameterError

LAWS = ("paper", "raibert", "height")
TARGET_APEX_MAX = 0.5  # m above l0: the height law's targets


@dataclass(frozen=True)
class LawConfig:
    """Which law runs and its gains."""

    law: str = "paper"          # paper | raibert | height
    taubar: float = 1.2         # Nm, stance torque level (paper; start value for height)
    kp: float = 80.0            # Nm/m, flight PD stiffness on the actuator length p
    kd: float = 10.0            # Nm s/m, flight PD damping on pdot
    raibert_step: float = 0.03  # m, actuator length step at bottom (raibert)
    raibert_kp: float = 400.0   # Nm/m, high-gain servo of the step
    raibert_kd: float = 20.0    # Nm s/m
    target_apex: float = 0.10   # m above l0 (height)
    height_gain: float = 0.5    # integral gain on the apex error, per hop (height)

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ParameterError(f"law = {self.law!r}: allowed: {', '.join(LAWS)}")
        for f in dataclasses.fields(self):
            if f.name == "law":
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ParameterError(f"{f.name} = {value!r}: a number is required")
            object.__setattr__(self, f.name, float(value))
            if not math.isfinite(value) or value < 0:
                raise ParameterError(f"{f.name} = {value}: allowed range is [0, inf)")
        if self.target_apex > TARGET_APEX_MAX:
            raise ParameterError(f"target_apex = {self.target_apex}: allowed range is "
                                 f"[0, {TARGET_APEX_MAX}] m")

    def check(self, params: HopperParams) -> LawConfig:
        """Itself, once its torque level is below the robot's stall torque."""
        if not self.taubar < params.tau_hat:
            raise ParameterError(f"taubar = {self.taubar}: allowed range is "
                                 f"[0, {params.tau_hat}) Nm (below the stall torque tau_hat)")
        return self

    def replace(self, **changes: Any) -> LawConfig:
        """A validated copy with ``changes``."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_section(cls, section: Mapping[str, Any], **overrides: Any) -> LawConfig:
        """From a configuration's controller section (unknown keys are other parameters of the
        node), then ``overrides`` that are not None."""
        names = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in section.items() if k in names}
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)
