"""Graph benchmarks (run: ./hopper bench, or python bench/bench_graph.py [lockstep_s] [rt_s]).

1. Lockstep: steps per second of the full graph (plant, estimator, controller) as separate
   processes and composed in one (``ros2 run hopper_bringup graph``), against the raw
   two-process std_msgs/Float64 ping-pong and the three-process ring of the same transport,
   measured in the same round. Targets: the separate processes at least 0.75 of the ring, the
   composed graph at least 3x the separate processes and 2x real time. Both with the
   processes where the kernel puts them and placed as ``./hopper run`` places a lockstep graph
   (``--cpus auto``: the control chain on one CPU), the rings then on that CPU too.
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

from graph_harness import Graph, unique_domain
from ring import ring_rate


def _graph(plant_overrides: dict, cpus: str = "", composed: bool = False, rt: int = 0):
    from hopper_bringup.config import default_config
    from hopper_bringup.launcher import write_overrides

    cfg = str(default_config())
    g = Graph(Path(tempfile.mkdtemp(prefix="hopper-bench-")))
    pin = {"cpus": cpus} if cpus else {}
    if rt:
        pin["rt_priority"] = rt
    extra = str(write_overrides(g.tmp, {"plant": {**plant_overrides, **pin}, "estimator": pin,
                                        "controller": pin}))
    if composed:
        g.start("hopper_bringup", "graph", "--params-file", cfg, "--params-file", extra)
        return g
    g.start("hopper_sim", "plant", "--params-file", cfg, "--params-file", extra)
    g.start("hopper_control", "estimator", "--params-file", cfg, "--params-file", extra)
    g.start("hopper_control", "controller", "--params-file", cfg, "--params-file", extra)
    return g


def diag_values(diags: list) -> dict[str, str]:
    """The values of the plant's newest /diagnostics message ({} before the first)."""
    return {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}


def lockstep(seconds: float, cpus: str = "", composed: bool = False) -> float:
    """Steps per second of a lockstep graph, from the plant's sim_time on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray

    g = _graph({}, cpus, composed)
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")

        def sim_time() -> float:
            return float(diag_values(diags).get("sim_time", 0.0))

        assert g.spin_until(lambda: sim_time() > 0.5, timeout=60)
        t0, s0 = time.monotonic(), sim_time()
        g.spin_until(lambda: False, timeout=seconds)
        g.spin_until(lambda: sim_time() > s0 + 0.001, timeout=5)
        return (sim_time() - s0) * 1000.0 / (time.monotonic() - t0)
    finally:
        g.close()


def realtime(seconds: float, cpus: str = "", rt: int = 0) -> dict[str, str]:
    """Measured inside the plant (its /diagnostics): periods it took late, and the latency from
    publishing a sample to receiving the command stamped with it."""
    from diagnostic_msgs.msg import DiagnosticArray

    g = _graph({"timing_mode": "realtime"}, cpus, rt=rt)
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")

        def vals() -> dict[str, str]:
            return diag_values(diags)

        assert g.spin_until(lambda: float(vals().get("sim_time", 0)) > 1.0, timeout=60)
        start = vals()
        g.spin_until(lambda: False, timeout=seconds)
        n = len(diags)
        g.spin_until(lambda: len(diags) > n, timeout=3)
        end = vals()
        end["late_ticks_run"] = str(int(end["late_ticks"]) - int(start["late_ticks"]))
        end["steps_run"] = str(int(end["steps"]) - int(start["steps"]))
        end["wall_run"] = (f"{float(end['monotonic_time']) - float(start['monotonic_time']):.2f}")
        return end
    finally:
        g.close()


def _target(value: float, target: float) -> str:
    """'(target >= 3: met)' or '(target >= 3: missed by 12 %)'."""
    if value >= target:
        return f"(target >= {target:g}: met)"
    return f"(target >= {target:g}: missed by {100 * (1 - value / target):.0f} %)"


def _under(value: float, limit: float, unit: str) -> str:
    """'(target < 0.5 %: met)' or '(target < 0.5 %: missed, 2.4x the limit)'."""
    if value < limit:
        return f"(target < {limit:g} {unit}: met)"
    return f"(target < {limit:g} {unit}: missed, {value / limit:.1f}x the limit)"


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
            composed = lockstep(ls_seconds, cpus, composed=True)
            rows[label].append((ping, ring3, steps, composed))
            print(f"round {r + 1}, {label}: ping-pong {ping:.0f} round trips/s, three-process "
                  f"ring {ring3:.0f} laps/s, lockstep graph {steps:.0f} steps/s (ratio to the "
                  f"ring {steps / ring3:.2f}), composed {composed:.0f} steps/s "
                  f"({composed / steps:.2f}x the separate processes)", flush=True)
    for label, _c in placements:
        ping, ring3, steps, composed = (float(np.median(c)) for c in zip(*rows[label]))
        ratio_ping = float(np.median([s_ / p_ for p_, _r, s_, _c in rows[label]]))
        ratio_ring = float(np.median([s_ / r_ for _p, r_, s_, _c in rows[label]]))
        gain = float(np.median([c_ / s_ for _p, _r, s_, c_ in rows[label]]))
        print(f"{label} (medians of {rounds} rounds): two-process ping-pong {ping:.0f} round "
              f"trips/s; three-process ring {ring3:.0f} laps/s; lockstep graph, separate "
              f"processes {steps:.0f} steps/s = {steps / 1000:.2f}x real time, ratio to the "
              f"ping-pong {ratio_ping:.2f}, to the ring {ratio_ring:.2f} "
              f"{_target(ratio_ring, 0.75)}; composed {composed:.0f} steps/s = "
              f"{composed / 1000:.2f}x real time {_target(composed / 1000, 2.0)}, "
              f"{gain:.2f}x the separate processes {_target(gain, 3.0)}")
    if rt_seconds <= 0:
        return
    from hopper_bringup.launcher import RT_PRIORITY

    for label, cpus in placements:
        # SCHED_FIFO only where the kernel places the nodes, as --cpus auto does: with every
        # node and its DDS threads at one FIFO priority on one CPU the graph did not start
        for prio in (0, RT_PRIORITY) if not cpus else (0,):
            rt = realtime(rt_seconds, cpus, prio)
            late, steps = int(rt["late_ticks_run"]), int(rt["steps_run"])
            sched = f"SCHED_FIFO {prio}" if prio else "normal scheduler"
            print(f"realtime 1 kHz, {label}, {sched}: {steps} steps in {rt['wall_run']} s of "
                  f"wall time, {late} periods taken late ({100 * late / max(steps, 1):.2f} %) "
                  f"{_under(100 * late / max(steps, 1), 0.5, '%')}, "
                  f"{rt['commands_later_than_period']} of {rt['commands_answered']} commands "
                  f"later than one period; sample -> command latency p50 "
                  f"{rt['latency_p50_ms']} ms, p99 {rt['latency_p99_ms']} ms (whole run incl. "
                  "start-up)", flush=True)


if __name__ == "__main__":
    main()
