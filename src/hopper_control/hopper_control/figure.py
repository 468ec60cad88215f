"""The leg drawn for a viewer: body, screw, ball nut, spring and lower leg along the vertical
axis of a fixed frame (z up, the ground at 0), from one state sample.

Heights follow the model (docs/model.md): the body at ``z``; in stance the toe is on the ground
and the leg is ``z`` long, in flight the lower leg hangs on its stop, ``l0`` below the body. The
ball nut travels ``p`` down the screw from its rest place (``p > 0`` compresses the spring), and
the spring fills the gap from the nut to the lower leg, so that its drawn length shrinks by
exactly its compression ``s0 - leg + p``. The other proportions (the body box, the parts'
radii, where the screw and the lower leg end) are for the eye only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

BODY = (0.16, 0.16, 0.08)  # m, the body box (x, y, z), its bottom at the hip
NUT_HEIGHT = 0.03  # m
MIN_SPRING = 0.005  # m, shortest spring drawn (the model's coil-bound is not drawn)
COILS = 8
POINTS_PER_COIL = 12


@dataclass(frozen=True)
class Part:
    """A vertical part: a box (``size`` x, y) or a cylinder (``size`` = diameter, diameter)
    from ``bottom`` to ``top``; or a helix (``points``) for the spring."""
    name: str
    shape: str  # "box", "cylinder" or "helix"
    bottom: float
    top: float
    size: tuple[float, float]
    rgba: tuple[float, float, float, float]
    points: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class LegFigure:
    """Proportions of the drawing for a leg of maximum length ``l0`` (m)."""
    l0: float
    upper: float = 0.0  # screw length from the hip to the nut at rest (default 0.2 l0)
    lower: float = 0.0  # lower leg length (default 0.45 l0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.l0) and self.l0 > 0.0):
            raise ValueError(f"l0 = {self.l0}: a leg length > 0 m")
        if self.upper == 0.0:
            object.__setattr__(self, "upper", 0.2 * self.l0)
        if self.lower == 0.0:
            object.__setattr__(self, "lower", 0.45 * self.l0)

    def toe(self, z: float, stance: bool) -> float:
        """Toe height: on the ground in stance, the lower leg on its stop in flight."""
        return 0.0 if stance else z - self.l0

    def parts(self, z: float, p: float, stance: bool) -> list[Part]:
        """Every part at body height ``z`` and nut travel ``p`` (m)."""
        toe = self.toe(z, stance)
        leg_top = toe + self.lower
        nut_top = z - self.upper - p
        nut_bottom = nut_top - NUT_HEIGHT
        spring_top = max(nut_bottom, leg_top + MIN_SPRING)
        grey, steel, dark = (0.55, 0.55, 0.6, 1.0), (0.75, 0.75, 0.8, 1.0), (0.2, 0.2, 0.25, 1.0)
        return [
            Part("ground", "box", -0.01, 0.0, (0.6, 0.6), (0.35, 0.45, 0.35, 1.0)),
            Part("body", "box", z, z + BODY[2], BODY[:2], (0.2, 0.4, 0.8, 1.0)),
            Part("screw", "cylinder", nut_bottom, z, (0.012, 0.012), steel),
            Part("ball_nut", "cylinder", nut_bottom, nut_top, (0.05, 0.05), dark),
            Part("spring", "helix", leg_top, spring_top, (0.04, 0.04), (0.9, 0.6, 0.1, 1.0),
                 helix(leg_top, spring_top, 0.02)),
            Part("lower_leg", "cylinder", toe, leg_top, (0.024, 0.024), grey),
        ]


def helix(bottom: float, top: float, radius: float) -> tuple[tuple[float, float, float], ...]:
    """Points of a coil spring on the vertical axis from ``bottom`` to ``top``."""
    n = COILS * POINTS_PER_COIL
    return tuple((radius * math.cos(2 * math.pi * i / POINTS_PER_COIL),
                  radius * math.sin(2 * math.pi * i / POINTS_PER_COIL),
                  bottom + (top - bottom) * i / n) for i in range(n + 1))


class Decimator:
    """Lets through one sample per ``1 / rate`` of sample time (0: none), whatever the wall
    rate at which the samples come (lockstep runs faster than real time)."""

    def __init__(self, rate: float) -> None:
        if not (math.isfinite(rate) and 0.0 <= rate <= 1000.0):
            raise ValueError(f"rate = {rate}: 0 (off) to 1000 Hz")
        self.period = 1.0 / rate if rate > 0 else math.inf
        self.next: float | None = None

    def due(self, t: float) -> bool:
        if self.period == math.inf:
            return False
        if self.next is None or t < self.next - 2 * self.period:  # the first, or a reset
            self.next = t + self.period
            return True
        if t < self.next:
            return False
        self.next += self.period  # on the grid of sample time; after a gap, from t
        if self.next <= t:
            self.next = t + self.period
        return True
