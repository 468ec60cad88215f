"""What stands between a torque command and the plant (pure; no ROS): validation, counting,
and the sample -> command latency."""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from dataclasses import dataclass, field

ABSURD_TORQUE = 10.0  # x tau_hat: a command beyond this is rejected, not merely saturated


@dataclass
class CommandGate:
    tau_hat: float                          # Nm
    period: float                           # s, control period (for "late" commands)
    counts: dict[str, int] = field(default_factory=lambda: {
        "rejected_nonfinite": 0, "rejected_absurd": 0, "stale_stamp": 0, "timeouts": 0,
        "steps": 0, "late_ticks": 0})
    _sent: OrderedDict = field(default_factory=OrderedDict)
    _latency: deque = field(default_factory=lambda: deque(maxlen=200_000))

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
            self._latency.append(wall - sent)

    def stats(self) -> dict[str, str]:
        """Counters, plus latency percentiles over the run once commands answered samples."""
        out = {k: str(v) for k, v in self.counts.items()}
        if self._latency:
            lat = sorted(self._latency)
            out.update(latency_p50_ms=f"{lat[len(lat) // 2] * 1e3:.3f}",
                       latency_p99_ms=f"{lat[int(len(lat) * 0.99)] * 1e3:.3f}",
                       commands_later_than_period=str(sum(1 for v in lat if v > self.period)),
                       commands_answered=str(len(lat)))
        return out
