"""Graph benchmarks (run: ./hopper bench, or python bench/bench_graph.py [lockstep_s] [rt_s]).

1. Lockstep: steps per second of the full graph (plant, estimator, controller as separate
   processes), divided by the raw two-process std_msgs/Float64 ping-pong rate of the same
   transport measured in the same run (and, for context, a three-process ring). Both with
   the processes where the kernel puts them and placed as ``./hopper run`` places a lockstep
   graph (``--cpus auto``: the control chain on one CPU), the ping-pong then on that CPU too.
2. Realtime at 1 kHz, in both placements (``./hopper run`` leaves a realtime graph to the
   kernel): deadline misses and the latency from a sensor sample to the command that answers
   it, both measured in the plant.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from graph_harness import Graph, unique_domain  # noqa: E402
from ring import ring_rate  # noqa: E402


def _graph(plant_overrides: dict, cpus: str = ""):
    from hopper_bringup.cli import default_config
    from hopper_bringup.launcher import write_overrides

    cfg = str(default_config())
    g = Graph(Path(tempfile.mkdtemp(prefix="hopper-bench-")))
    pin = {"cpus": cpus} if cpus else {}
    extra = str(write_overrides(g.tmp, {"plant": {**plant_overrides, **pin}, "estimator": pin,
                                        "controller": pin}))
    g.start("hopper_sim", "plant", "--params-file", cfg, "--params-file", extra)
    g.start("hopper_control", "estimator", "--params-file", cfg, "--params-file", extra)
    g.start("hopper_control", "controller", "--params-file", cfg, "--params-file", extra)
    return g


def lockstep(seconds: float, cpus: str = "") -> float:
    from diagnostic_msgs.msg import DiagnosticArray

    g = _graph({}, cpus)
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")

        def sim_time() -> float:
            vals = {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}
            return float(vals.get("sim_time", 0.0))

        assert g.spin_until(lambda: sim_time() > 0.5, timeout=60)
        t0, s0 = time.monotonic(), sim_time()
        g.spin_until(lambda: False, timeout=seconds)
        g.spin_until(lambda: sim_time() > s0 + 0.001, timeout=5)
        return (sim_time() - s0) * 1000.0 / (time.monotonic() - t0)
    finally:
        g.close()


def realtime(seconds: float, cpus: str = "") -> dict[str, str]:
    """Measured inside the plant (its /diagnostics): periods it took late, and the latency from
    publishing a sample to receiving the command stamped with it."""
    from diagnostic_msgs.msg import DiagnosticArray

    g = _graph({"timing_mode": "realtime"}, cpus)
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")

        def vals() -> dict[str, str]:
            return {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}

        assert g.spin_until(lambda: float(vals().get("sim_time", 0)) > 1.0, timeout=60)
        start = vals()
        g.spin_until(lambda: False, timeout=seconds)
        n = len(diags)
        g.spin_until(lambda: len(diags) > n, timeout=3)
        end = vals()
        end["late_ticks_run"] = str(int(end["late_ticks"]) - int(start["late_ticks"]))
        end["steps_run"] = str(int(end["steps"]) - int(start["steps"]))
        end["wall_run"] = f"{float(end['wall_time']) - float(start['wall_time']):.2f}"
        return end
    finally:
        g.close()


def main() -> None:
    from hopper_bringup.launcher import placement

    ls_seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 8.0
    rt_seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 60.0
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    chain, _rest = placement("auto")  # as ./hopper run places the graph (this process, which
    # only reads /diagnostics at 1 Hz, stays unpinned: its children inherit its CPU mask)
    placements = [("kernel's placement", "")] + ([(f"on CPU {chain}", chain)] if chain else [])
    # interleaved rounds: this shared machine's speed drifts by 2x within minutes, so each
    # ratio is taken between measurements seconds apart, and the medians are reported
    rows: dict[str, list] = {label: [] for label, _c in placements}
    for r in range(rounds):
        for label, cpus in placements:
            ping = ring_rate(2, 4.0, unique_domain(), cpus)
            ring3 = ring_rate(3, 4.0, unique_domain(), cpus)
            steps = lockstep(ls_seconds, cpus)
            rows[label].append((ping, ring3, steps))
            print(f"round {r + 1}, {label}: ping-pong {ping:.0f} round trips/s, three-process "
                  f"ring {ring3:.0f} laps/s, lockstep graph {steps:.0f} steps/s; ratios "
                  f"{steps / ping:.2f}, {steps / ring3:.2f}", flush=True)
    for label, _c in placements:
        ping, ring3, steps = (float(np.median(c)) for c in zip(*rows[label]))
        ratio_ping = float(np.median([s_ / p_ for p_, _r, s_ in rows[label]]))
        ratio_ring = float(np.median([s_ / r_ for _p, r_, s_ in rows[label]]))
        print(f"{label}: two-process ping-pong {ping:.0f} round trips/s; three-process ring "
              f"{ring3:.0f} laps/s; lockstep graph {steps:.0f} steps/s = {steps / 1000:.2f}x "
              f"real time at 1 kHz (target >= 1.5x); ratio to the ping-pong rate "
              f"{ratio_ping:.2f}, to the three-process ring {ratio_ring:.2f} (medians of "
              f"{rounds} rounds)")
    if rt_seconds <= 0:
        return
    for label, cpus in placements:
        rt = realtime(rt_seconds, cpus)
        print(f"realtime 1 kHz, {label}: {rt['steps_run']} steps in {rt['wall_run']} s of wall "
              f"time, {rt['late_ticks_run']} periods taken late (deadline misses), "
              f"{rt['commands_later_than_period']} of {rt['commands_answered']} commands later "
              f"than one period; sample -> command latency p50 {rt['latency_p50_ms']} ms, "
              f"p99 {rt['latency_p99_ms']} ms (whole run incl. start-up)", flush=True)


if __name__ == "__main__":
    main()
