"""Back-pressure from a recorder on a lockstep plant (pure; no ROS).

In lockstep the plant runs as fast as its controller answers, which on a loaded machine can be
faster than a recorder writes. A reliable writer keeps only its history depth for a reader that
falls behind, so without a brake the bag would lose samples. The recorder reports the stamp of
the newest sample it has written; the plant holds its next sample while that report is more than
``max_lag`` of simulated time behind, for as long as the recorder lives (however slow it is: a
lockstep run does not depend on the machine's load). A recorder that is gone (it left the graph,
or its DDS liveliness lease expired: killed) is given up on, counted, and the run goes on
without the brake until it reports again.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class RecorderPace:
    max_lag: float                 # s of simulated time the recorder may be behind
    recorded: float | None = None  # s, sim time of the newest sample the recorder wrote
    holding: bool = False          # a sample is held back now
    holds: int = 0                 # samples held back for the recorder
    abandoned: int = 0             # holds given up (recorder gone)

    def __post_init__(self) -> None:
        if not self.max_lag > 0.0:
            raise ValueError(f"max_lag = {self.max_lag}: must be > 0 s")

    def progress(self, t_recorded: float) -> None:
        """The recorder wrote the sample stamped ``t_recorded`` [s] (the latest, not the largest:
        a plant reset starts its clock at 0 again)."""
        self.recorded = t_recorded

    def hold(self, t_sim: float) -> bool:
        """True if the sample for ``t_sim`` must wait for the recorder (starts a hold)."""
        if self.recorded is None or t_sim - self.recorded <= self.max_lag:
            return False
        if not self.holding:
            self.holding = True
            self.holds += 1
        return True

    def release(self, t_sim: float, recorder_alive: bool) -> bool:
        """During a hold: True once the held sample may go out (the recorder caught up, or it is
        gone)."""
        if not self.holding:
            return True
        caught_up = self.recorded is not None and t_sim - self.recorded <= self.max_lag
        if not caught_up:
            if recorder_alive:
                return False
            self.abandoned += 1
            self.recorded = None  # no brake until the recorder reports again
        self.holding = False
        return True

    def cancel(self) -> None:
        """Forget a hold (the plant was reset)."""
        self.holding = False
