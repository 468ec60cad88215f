"""The gate between torque commands and the plant."""

import math

import pytest

from hopper_sim.command_gate import CommandGate


@pytest.mark.parametrize("torque,ok,counter", [
    (1.0, True, None), (-17.8, True, None), (17.81, False, "rejected_absurd"),
    (1e9, False, "rejected_absurd"), (math.nan, False, "rejected_nonfinite"),
    (math.inf, False, "rejected_nonfinite"), (-math.inf, False, "rejected_nonfinite")])
def test_valid_rejects_and_counts(torque, ok, counter):
    gate = CommandGate(tau_hat=1.78, period=1e-3)
    assert gate.valid(torque) is ok
    if counter:
        assert gate.counts[counter] == 1
    assert sum(gate.counts.values()) == (0 if ok else 1)


def test_latency_pairs_commands_with_their_samples():
    gate = CommandGate(tau_hat=1.78, period=1e-3)
    for k in range(100):
        gate.sample_sent(k * 1_000_000, wall=k * 1e-3)
        gate.command_received(k * 1_000_000, wall=k * 1e-3 + (0.5e-3 if k % 10 else 3e-3))
    gate.command_received(999_000_000, wall=1.0)  # answers no sample: not counted
    s = gate.stats()
    assert s["commands_answered"] == "100" and s["commands_later_than_period"] == "10"
    assert float(s["latency_p50_ms"]) == pytest.approx(0.5)
    assert float(s["latency_p99_ms"]) == pytest.approx(3.0)
