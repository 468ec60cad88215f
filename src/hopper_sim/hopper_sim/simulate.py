"""Run the paper's controller on the exact model in-process and tabulate every hop."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hopper_sim.hybrid import Event, HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams

HOP_KEYS = ("hop", "t_touchdown", "touchdown_velocity", "liftoff_velocity", "stance_duration",
            "flight_duration", "apex_height", "motor_energy", "mean_stance_power", "peak_power",
            "peak_torque", "touchdown_loss", "liftoff_loss")


@dataclass
class HopRecord:
    """One completed hop, touchdown to the next touchdown (SI units)."""

    hop: int
    t_touchdown: float
    touchdown_velocity: float
    liftoff_velocity: float
    stance_duration: float
    flight_duration: float
    apex_height: float
    motor_energy: float
    mean_stance_power: float
    peak_power: float
    peak_torque: float
    touchdown_loss: float
    liftoff_loss: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)



class HopTracker:
    """Builds :class:`HopRecord` rows from the simulator's events and ledger."""

    def __init__(self) -> None:
        self.rows: list[HopRecord] = []
        self._open: dict[str, float] | None = None
        self._peak_power = 0.0
        self._peak_torque = 0.0

    def sample(self, sim: HybridSimulator) -> None:
        if sim.phase == Phase.STANCE and self._open is not None and "t_lo" not in self._open:
            tau = sim.applied_torque()
            self._peak_power = max(self._peak_power, tau * sim.y[3] / sim.params.r)
            self._peak_torque = max(self._peak_torque, abs(tau))

    def on_events(self, sim: HybridSimulator, events: list[Event]) -> None:
        for ev in events:
            if ev.kind == "touchdown":
                if self._open is not None and "apex" in self._open:
                    o = self._open
                    stance = o["t_lo"] - o["t_td"]
                    self.rows.append(HopRecord(
                        hop=int(o["hop"]), t_touchdown=o["t_td"], touchdown_velocity=o["v_td"],
                        liftoff_velocity=o["v_lo"], stance_duration=stance,
                        flight_duration=ev.t - o["t_lo"], apex_height=o["apex"],
                        motor_energy=o["work"], mean_stance_power=o["work"] / stance,
                        peak_power=o["peak_power"], peak_torque=o["peak_torque"],
                        touchdown_loss=o["td_loss"], liftoff_loss=o["lo_loss"]))
                self._open = {"hop": sim.hops, "t_td": ev.t, "v_td": ev.before.zdot,
                              "td_loss": 0.5 * sim.params.m_t * ev.before.zdot ** 2,
                              "w0": ev.stance_work, "lo0": sim.ledger.liftoff_loss}
                self._peak_power = 0.0
                # the torque at the touchdown instant (sim.y is already later in the stance)
                y_td = np.array([*ev.after, 1.0, sim.y[5]])
                tau0 = abs(sim.law.vector(Phase.STANCE) @ y_td)
                self._peak_torque = min(tau0, sim.params.tau_hat)
            elif ev.kind == "liftoff" and self._open is not None:
                self._open.update(t_lo=ev.t, v_lo=ev.after.zdot,
                                  work=ev.stance_work - self._open["w0"],
                                  lo_loss=sim.ledger.liftoff_loss - self._open["lo0"],
                                  peak_power=self._peak_power, peak_torque=self._peak_torque)
            elif ev.kind == "apex" and self._open is not None and "t_lo" in self._open:
                self._open["apex"] = ev.after.z


def simulate_paper(params: HopperParams, gains: LawConfig, drop_height: float,
                   duration: float, sample_period: float = 1e-3
                   ) -> tuple[list[HopRecord], HybridSimulator]:
    """Drop from rest at ``drop_height`` (p at its stop) and hop with the paper's law (its
    ``taubar``, ``kp`` and ``kd`` from ``gains``).

    Peak power and torque are taken at ``sample_period`` steps in stance; everything else is from
    the exactly located events and the exact energy ledger.
    """
    gains.check(params)
    if drop_height < params.l0:
        raise ModelError(f"drop_height = {drop_height} m: allowed range is [l0 = {params.l0} m, "
                         "inf): the drop starts in flight")
    if duration <= 0:
        raise ModelError(f"duration = {duration} s: must be > 0")
    sim = HybridSimulator(params, TorqueLaw.paper(params, gains.taubar, gains.kp, gains.kd,
                                                  p_ref=params.p_min))
    sim.reset(State(drop_height, 0.0, params.p_min, 0.0))
    tracker = HopTracker()
    while sim.t < duration - 1e-12:
        step = sample_period if sim.phase == Phase.STANCE else sim.max_step
        events = sim.advance(min(step, duration - sim.t))
        tracker.on_events(sim, events)
        tracker.sample(sim)
    return tracker.rows, sim


def steady_state(rows: list[HopRecord], window: int = 5, tol: float = 1e-3) -> bool:
    """True when the last ``window`` apex heights agree within ``tol`` metres."""
    if len(rows) < window:
        return False
    apexes = [r.apex_height for r in rows[-window:]]
    return max(apexes) - min(apexes) <= tol
