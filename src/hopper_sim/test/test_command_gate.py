"""The gate between torque commands and the plant."""

import math

import numpy as np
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
    # percentiles to the 10 us of the histogram's bins
    assert float(s["latency_p50_ms"]) == pytest.approx(0.5, abs=0.0101)
    assert float(s["latency_p99_ms"]) == pytest.approx(3.0, abs=0.0101)


def test_latency_percentiles_of_a_long_run_and_answers_later_than_the_histogram():
    gate = CommandGate(tau_hat=1.78, period=1e-3)
    rng = np.random.default_rng(3)
    lat = rng.exponential(0.6e-3, 50_000)
    lat[:100] = 0.5  # half a second late: beyond the histogram's range, still counted
    for k, v in enumerate(lat):
        gate.sample_sent(k, wall=0.0)
        gate.command_received(k, wall=float(v))
    s = gate.stats()
    assert s["commands_answered"] == "50000"
    assert s["commands_later_than_period"] == str(int(np.sum(lat > 1e-3)))
    assert float(s["latency_p50_ms"]) == pytest.approx(np.median(lat) * 1e3, abs=0.0101)
    assert float(s["latency_p99_ms"]) == pytest.approx(np.quantile(lat, 0.99) * 1e3, abs=0.0101)
