"""What stands between a torque command and the plant (pure; no ROS): validation, counting,
and the sample -> command latency."""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

ABSURD_TORQUE = 10.0  # x tau_hat: a command beyond this is rejected, not merely saturated
LATENCY_BIN = 10e-6  # s, resolution of the latency percentiles
LATENCY_BINS = 10_000  # up to 0.1 s; later answers count in the last bin


@dataclass
class CommandGate:
    tau_hat: float                          # Nm
    period: float                           # s, control period (for "late" commands)
    counts: dict[str, int] = field(default_factory=lambda: {
        "rejected_nonfinite": 0, "rejected_absurd": 0, "stale_stamp": 0, "timeouts": 0,
        "steps": 0, "late_ticks": 0, "samples_sent_again": 0})
    _sent: OrderedDict = field(default_factory=OrderedDict)
    # a histogram, not a list: the percentiles of a long run then cost no sort in the loop
    # (sorting 30,000 latencies once a second made a 1 kHz realtime plant late)
    _latency: list = field(default_factory=lambda: [0] * (LATENCY_BINS + 1))
    _answered: int = 0
    _late: int = 0

    def valid(self, torque: float) -> bool:
        """A finite torque within ABSURD_TORQUE x tau_hat; anything else is counted, refused."""
        if not math.isfinite(torque):
            self.counts["rejected_nonfinite"] += 1
            return False
        if abs(torque) > ABSURD_TORQUE * self.tau_hat:
            self.counts["rejected_absurd"] += 1
            return False
        return True

    def sample_sent(self, stamp_ns: int, wall: float) -> None:
        self._sent[stamp_ns] = wall
        if len(self._sent) > 200:
            self._sent.popitem(last=False)

    def command_received(self, stamp_ns: int, wall: float) -> None:
        sent = self._sent.pop(stamp_ns, None)
        if sent is not None:
            lat = wall - sent
            self._latency[min(int(lat / LATENCY_BIN), LATENCY_BINS)] += 1
            self._answered += 1
            self._late += lat > self.period

    def stats(self) -> dict[str, str]:
        """Counters, plus latency percentiles over the run once commands answered samples."""
        out = {k: str(v) for k, v in self.counts.items()}
        if self._answered:
            cum = np.cumsum(self._latency)

            def pct(q: float) -> str:  # ms, the upper edge of the bin holding the q-quantile
                return f"{(np.searchsorted(cum, q * self._answered) + 1) * LATENCY_BIN * 1e3:.3f}"

            out.update(latency_p50_ms=pct(0.5), latency_p99_ms=pct(0.99),
                       commands_later_than_period=str(self._late),
                       commands_answered=str(self._answered))
        return out
