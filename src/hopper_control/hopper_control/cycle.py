"""The hopping cycle's events from a stream of state samples, and each hop's figures (pure).

The estimator decides the phase; the events follow from the sequence of samples alone:
TOUCHDOWN and LIFTOFF where the phase changes, BOTTOM at the first stance sample after the
touchdown sample whose body velocity is >= 0, APEX at the first flight sample after the liftoff
sample whose body velocity is <= 0. The estimator publishes them on ``/hopper/events``; the
controller derives the same events from ``/hopper/state`` with this tracker, so that what it does
at a sample never depends on which of two topics' messages reached it first (two topics have no
order between them, and a lockstep run must come out the same on a busy machine).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from hopper_sim.model import Phase


class EventKind(IntEnum):
    """Values match ``hopper_msgs/PhaseEvent``."""

    TOUCHDOWN = 0
    BOTTOM = 1
    LIFTOFF = 2
    APEX = 3


class CycleTracker:
    """Feed it every sample's phase and body velocity; it says which event the sample holds."""

    def __init__(self) -> None:
        self.phase: Phase | None = None
        self.bottom_done = True
        self.apex_done = True

    def reset(self, phase: Phase | None = None) -> None:
        """Start (again) mid-run in ``phase``: no BOTTOM or APEX before the next phase change."""
        self.phase = phase
        self.bottom_done = self.apex_done = True

    def update(self, phase: Phase, zdot: float) -> EventKind | None:
        """The event at this sample, if any (at most one: a phase change takes precedence)."""
        prev, self.phase = self.phase, phase
        if prev is None:  # the first sample: no event, whatever the phase
            return None
        if prev == Phase.FLIGHT and phase == Phase.STANCE:
            self.bottom_done = False
            return EventKind.TOUCHDOWN
        if prev == Phase.STANCE and phase == Phase.FLIGHT:
            self.apex_done = False
            return EventKind.LIFTOFF
        if phase == Phase.STANCE and not self.bottom_done and zdot >= 0:
            self.bottom_done = True
            return EventKind.BOTTOM
        if phase == Phase.FLIGHT and not self.apex_done and zdot <= 0:
            self.apex_done = True
            return EventKind.APEX
        return None


@dataclass(frozen=True)
class HopFigures:
    """One finished hop, as ``hopper_msgs/HopSummary`` reports it (SI units)."""

    hop: int
    apex_height: float         # m, body height at the apex after liftoff
    touchdown_velocity: float  # m/s
    liftoff_velocity: float    # m/s
    stance_duration: float     # s
    flight_duration: float     # s, liftoff to the next touchdown
    motor_energy: float        # J, motor work over the stance samples
    mean_stance_power: float   # W
    peak_power: float          # W
    peak_torque: float         # Nm, largest |commanded torque| in stance


class HopLedger:
    """Sums each hop's motor work from the commands and states a controller sees; a hop is
    complete at the next touchdown (its flight duration is known only then)."""

    def __init__(self, r: float) -> None:
        self.r = r  # m/rad, ball screw lead / 2 pi: motor speed = pdot / r
        self.hop: dict = {}
        self.t_prev: float | None = None

    def event(self, kind: EventKind, t: float, hop: int, z: float, zdot: float
              ) -> HopFigures | None:
        """An event at sample time ``t`` [s]; returns the hop a touchdown completes."""
        h = self.hop
        done = None
        if kind == EventKind.TOUCHDOWN:
            if "apex" in h:
                stance = h["t_lo"] - h["t_td"]
                done = HopFigures(h["hop"], h["apex"], h["v_td"], h["v_lo"], stance,
                                  t - h["t_lo"], h["energy"], h["energy"] / stance,
                                  h["peak_power"], h["peak_torque"])
            self.hop = {"hop": hop, "t_td": t, "v_td": zdot, "energy": 0.0,
                        "peak_power": 0.0, "peak_torque": 0.0}
        elif kind == EventKind.LIFTOFF and "t_td" in h:
            h.update(t_lo=t, v_lo=zdot)
        elif kind == EventKind.APEX and "t_lo" in h:
            h["apex"] = z
        return done

    def sample(self, t: float, phase: Phase, torque: float, pdot: float) -> None:
        """The torque commanded at sample ``t`` [s], held until the next sample."""
        h = self.hop
        if phase == Phase.STANCE and "t_td" in h and "t_lo" not in h:
            power = torque * pdot / self.r
            dt = 0.0 if self.t_prev is None else t - self.t_prev
            h["energy"] += power * dt
            h["peak_power"] = max(h["peak_power"], power)
            h["peak_torque"] = max(h["peak_torque"], abs(torque))
        self.t_prev = t
