"""Sweep benchmark: the README's 56-point sweep (taubar 0.9..1.6 x 8, kp 40..160 x 7, 15 s
per point) computed by the batch path (`hopper_design.sweep.evaluate_batch`, what
``./hopper sweep`` runs) and by the per-point path it replaced (`evaluate`, one point at a
time on the single-run simulator), in interleaved rounds of the same run. The per-point path
is timed in one process and over a process pool of as many workers as the engine has threads
(the old ``./hopper sweep`` default), so the batch is compared with the same cores. The
per-point path runs in a process of its own, started once: its pool's workers are forked from
that process, never from the one that times the batch, whose memory the fork would leave
shared and copied on its next writes (about 13,000 page faults on the batch after each fork,
up to about 25 ms: a cost no sweep has). Prints the medians, the ratios against the target,
the largest difference of the rows, and the batch kernel's throughput on the points' settling
runs.

``--memory N`` instead runs an N-point sweep of short runs through ``sweep.run`` (the CSV
written as chunks finish) and prints the peak resident memory at 1/4, 1/2 and all of it.

Run: python bench/bench_sweep.py [rounds]   |   python bench/bench_sweep.py --memory 100000
"""

from __future__ import annotations

import math
import resource
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numba
from baseline import forking, server

from hopper_design.sweep import evaluate, evaluate_batch, grid, parse_axis, run
from hopper_sim.batch import simulate_batch
from hopper_sim.hybrid import TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import State
from hopper_sim.params import HopperParams

TARGET = 20.0  # the batch path against the per-point path on the same cores
AXES = ("taubar=0.9:1.6:8", "kp=40:160:7")
DURATION, DROP = 15.0, 0.70


def _per_point(points, prm, gains, workers: int) -> list[dict]:
    if workers == 1:
        return [evaluate(p, prm, gains, DROP, DURATION) for p in points]
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(evaluate, points, [prm] * len(points), [gains] * len(points),
                             [DROP] * len(points), [DURATION] * len(points)))


def _per_point_server(conn, points, prm, gains) -> None:
    """The per-point path on request, in a process of its own, on the batch's points:
    ``workers`` in, (seconds, rows) out, until None comes (:mod:`baseline`)."""
    forking()
    evaluate(points[0], prm, gains, DROP, 2.0)  # load the compiled engine
    conn.send("ready")
    while (workers := conn.recv()) is not None:
        t0 = time.perf_counter()
        rows = _per_point(points, prm, gains, workers)
        conn.send((time.perf_counter() - t0, rows))


def _largest_difference(a: list[dict], b: list[dict]) -> float:
    worst = 0.0
    for ra, rb in zip(a, b):
        for k, va in ra.items():
            vb = rb[k]
            if isinstance(va, str) or (math.isnan(va) and math.isnan(vb)) or va == vb:
                continue
            worst = max(worst, abs(va - vb) / max(abs(va), 1e-12))
    return worst


def speed(rounds: int) -> None:
    prm, gains = HopperParams(), LawConfig()
    points = grid([parse_axis(a) for a in AXES])[:]
    threads = numba.get_num_threads()
    t0 = time.perf_counter()
    evaluate_batch(points[:2], prm, gains, DROP, 2.0)  # compile, or load the compiled engine
    times: dict[str, list[float]] = {"batch": [], "per-point, 1 process": [],
                                     f"per-point, {threads} processes": []}
    with server(_per_point_server, points, prm, gains) as conn:
        print(f"engine ready in {time.perf_counter() - t0:.1f} s (compiled once, then cached)")
        for _ in range(rounds):
            t0 = time.perf_counter()
            batch = evaluate_batch(points, prm, gains, DROP, DURATION)
            times["batch"].append(time.perf_counter() - t0)
            for name, workers in ((f"per-point, {threads} processes", threads),
                                  ("per-point, 1 process", 1)):
                conn.send(workers)
                seconds, single = conn.recv()
                times[name].append(seconds)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{len(points)} points x {DURATION:.0f} s, {rounds} interleaved rounds; medians:")
    for name, v in times.items():
        print(f"  {name}: {med[name]:.3f} s (rounds: {', '.join(f'{x:.3f}' for x in v)})")
    for name in times:
        if name != "batch":
            ratio = med[name] / med["batch"]
            verdict = "met" if ratio >= TARGET else f"NOT met (by {TARGET / ratio:.2f}x)"
            print(f"  batch vs {name}: {ratio:.1f}x; target {TARGET:.0f}x: {verdict}")
    print(f"  largest relative difference of the rows, batch vs per-point: "
          f"{_largest_difference(single, batch):.1e}")
    laws = [TorqueLaw.paper(prm, p["taubar"], p["kp"], gains.kd, p_ref=prm.p_min)
            for p in points]
    x0 = [State(DROP, 0.0, prm.p_min, 0.0)] * len(points)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        simulate_batch([prm] * len(points), laws, x0, DURATION)
        best = min(best, time.perf_counter() - t0)
    print(f"batch kernel on the points' settling runs: {len(points) * DURATION / best:,.0f} "
          f"simulated s per s (best of 3, {threads} threads)")


def memory(n: int) -> None:
    side = round(n ** 0.25)
    axes = [parse_axis(f"taubar=1.0:1.5:{side}"), parse_axis(f"kp=60:140:{side}"),
            parse_axis(f"kd=6:14:{side}"), parse_axis(f"k=3500:4500:{max(1, n // side ** 3)}")]
    points = grid(axes)
    marks = {len(points) // 4, len(points) // 2}
    t0 = time.perf_counter()

    def report(done: int, total: int, computed: int, elapsed: float) -> None:
        if done in marks or done == total or any(done - 128 < m <= done for m in marks):
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"  {done:>8}/{total} points, {computed / elapsed:,.0f} points/s, peak RSS "
                  f"{peak:,.0f} MB", flush=True)
            marks.discard(min(marks, default=-1, key=lambda m: abs(m - done)))

    with tempfile.TemporaryDirectory() as out:
        print(f"{len(points)} points ({' x '.join(str(len(a[1])) for a in axes)}), 1 s each:")
        res = run(points, Path(out), HopperParams(), LawConfig(), DROP, 1.0, progress=report)
        lines = sum(1 for _ in open(Path(out) / "sweep.csv")) - 1
    print(f"{res.computed} computed, {lines} CSV rows, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--memory":
        memory(int(sys.argv[2]))
    else:
        speed(int(sys.argv[1]) if len(sys.argv) > 1 else 3)
