"""A whole short run's wall time, start to summary: ``./hopper run --duration 2`` (separate
processes, lockstep) with the graph's DDS profile (hopper_runtime/fastdds.xml) against Fast
DDS's own defaults (an empty profile file in ``FASTRTPS_DEFAULT_PROFILES_FILE``), in
interleaved rounds of the same run; medians and their ratio. The simulated 2 s take well under
a second of stepping: the rest is start-up (processes, discovery) and the exit (each node's wait
for its readers' acknowledgements), which the graph tests pay once per graph.

Run: python bench/bench_startup.py [rounds]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hopper_runtime import dds

EMPTY = ('<?xml version="1.0" encoding="UTF-8" ?>\n'
         '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"/>\n')


def _run(profile: str) -> float:
    env = {**os.environ, dds.PROFILES_ENV: profile}
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "run", "--duration", "2"],
                         capture_output=True, text=True, env=env, timeout=300)
    took = time.perf_counter() - t0
    if out.returncode != 0 or "summary: 4 hops" not in out.stdout:
        raise SystemExit(f"the run failed:\n{out.stdout}{out.stderr}")
    return took


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    empty = Path(tempfile.mkdtemp(prefix="hopper-bench-")) / "fastdds_defaults.xml"
    empty.write_text(EMPTY)
    ours, theirs = "the graph's profile", "Fast DDS's defaults"
    paths = {ours: str(dds.PROFILES), theirs: str(empty)}
    times: dict[str, list[float]] = {name: [] for name in paths}
    for _ in range(rounds):
        for name, profile in paths.items():
            times[name].append(_run(profile))
    med = {name: statistics.median(t) for name, t in times.items()}
    for name, t in times.items():
        print(f"{name:22s} median {med[name]:.2f} s  rounds "
              + ", ".join(f"{x:.2f}" for x in t))
    print(f"ratio (defaults / profile): {med[theirs] / med[ours]:.2f}x")


if __name__ == "__main__":
    main()
