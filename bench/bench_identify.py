"""Identification benchmark: the README's case (an 8 s simulator run with F_p 3.5, F_z 2.5,
F_a 1.0, c 8.0, fitted from Table 1's values, 4 hops), made in-process the way the plant node
records it, fitted by the batch path (`identify`: every Jacobian's replays one batch on the
compiled engine) and by the stepwise path it replaced (`identify(stepwise=True)`: each hop
replayed on the single-run simulator, the hops over as many local processes as the engine has
threads, as ``./hopper identify`` did), in interleaved rounds of the same run. Prints the
medians, the ratio against the target and whether the estimates agree.

Run: python bench/bench_identify.py [rounds]
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "hopper_ident" / "test"))
from ident_synth import make_run

from hopper_ident.identify import DEFAULT_FIT, identify
from hopper_ident.replay import from_run
from hopper_sim.params import HopperParams

TARGET = 20.0
TRUE = HopperParams(F_p=3.5, F_z=2.5, F_a=1.0, c=8.0)


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    run, _ = make_run(TRUE, 8.0)
    rec = from_run(run, "bench")
    threads = numba.get_num_threads()
    identify(rec, HopperParams(), DEFAULT_FIT, max_hops=3)  # compile, or load the engine
    times: dict[str, list[float]] = {"batch": [], f"stepwise, {threads} processes": []}
    fits = {}
    for _ in range(rounds):
        for name in times:
            t0 = time.perf_counter()
            fits[name] = identify(rec, HopperParams(), DEFAULT_FIT, max_hops=4,
                                  stepwise=name != "batch", workers=threads)
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"identification of {', '.join(DEFAULT_FIT)} from an 8 s run, 4 hops, {rounds} "
          "interleaved rounds; medians:")
    for name, v in times.items():
        print(f"  {name}: {med[name]:.2f} s (rounds: {', '.join(f'{x:.2f}' for x in v)}; "
              f"{fits[name].evaluations} model evaluations)")
    slow = [k for k in times if k != "batch"][0]
    ratio = med[slow] / med["batch"]
    verdict = "met" if ratio >= TARGET else f"NOT met (by {TARGET / ratio:.2f}x)"
    print(f"  batch vs {slow}: {ratio:.1f}x; target {TARGET:.0f}x: {verdict}")
    a, b = fits["batch"].estimate, fits[slow].estimate
    worst = max(abs(a[k] - b[k]) / abs(b[k]) for k in a)
    print(f"  estimates: {', '.join(f'{k} {v:.6g}' for k, v in a.items())}; largest relative "
          f"difference between the paths {worst:.1e}")


if __name__ == "__main__":
    main()
