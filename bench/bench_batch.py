"""Batch simulator benchmark: a sweep of the paper law's taubar x kp (exact events), run by the
batch simulator over all points at once and by the single-run simulator on every 4th point,
in the same run. Prints simulated seconds per wall-clock second of both, their ratio, and the
largest difference between the two on the shared points.

Run: ./hopper bench   (or: python bench/bench_batch.py [points_per_axis] [seconds_per_point])
"""

from __future__ import annotations

import sys
import time

import numpy as np

from hopper_sim.batch import simulate_batch
from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import State
from hopper_sim.params import HopperParams

TARGET = 25_000.0  # simulated s per wall s over a sweep, on this 2-core machine


def main() -> None:
    n_axis = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    duration = float(sys.argv[2]) if len(sys.argv) > 2 else 30.0
    prm, g = HopperParams(), LawConfig(taubar=1.0)
    x0 = State(0.70, 0.0, prm.p_min, 0.0)
    laws = [TorqueLaw.paper(prm, tb, kp, g.kd, p_ref=prm.p_min)
            for tb in np.linspace(0.9, 1.6, n_axis) for kp in np.linspace(40.0, 160.0, n_axis)]
    n = len(laws)
    t0 = time.perf_counter()
    simulate_batch([prm], laws[:1], [x0], 0.1)  # compile, or load the compiled kernel
    warm = HybridSimulator(prm, laws[0])  # and the single run's: neither timing includes it
    warm.reset(x0)
    warm.advance(0.5)
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s (compiled once, then cached)")
    best_batch = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        res = simulate_batch([prm] * n, laws, [x0] * n, duration)
        best_batch = min(best_batch, time.perf_counter() - t0)
    subset = list(range(0, n, 4))
    t0 = time.perf_counter()
    singles = []
    for i in subset:
        sim = HybridSimulator(prm, laws[i])
        sim.reset(x0)
        sim.advance(duration)
        singles.append(sim)
    t_single = time.perf_counter() - t0
    diff = 0.0
    for i, sim in zip(subset, singles):
        ref = np.array([e.after.z for e in sim.events if e.kind == "apex"])
        got = res.apexes(i)
        assert len(ref) == len(got), (i, len(ref), len(got))
        diff = max(diff, float(np.max(np.abs(ref - got), initial=0.0)),
                   float(np.max(np.abs(res.final[i] - np.array(sim.state)))))
    rate_batch = n * duration / best_batch
    rate_single = len(subset) * duration / t_single
    events = sum(len(e) for e in res.events)
    print(f"sweep: {n} points x {duration:.0f} s, {events} events in all")
    print(f"single-run simulator, one process: {rate_single:,.0f} simulated s per s "
          f"({len(subset)} points)")
    print(f"batch simulator, all cores: {rate_batch:,.0f} simulated s per s (best of 3); "
          f"ratio {rate_batch / rate_single:.1f}x; target {TARGET:,.0f}: "
          f"{'met' if rate_batch >= TARGET else 'NOT met'}")
    print(f"largest difference batch - single on {len(subset)} points (apexes, final states): "
          f"{diff:.1e}")


if __name__ == "__main__":
    main()
