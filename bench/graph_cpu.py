"""Where a lockstep step's time goes: CPU time per step of each process of the separate-process
graph (run: python bench/graph_cpu.py [CPUS] [SECONDS]; CPUS '' leaves placement to the
kernel, default: the CPU ``./hopper run --cpus auto`` puts the chain on).

Read from /proc/PID/stat (user + system) over SECONDS of a running graph, divided by the steps
the plant took meanwhile (its sim_time on /diagnostics), and, for a pinned chain, how much of
that CPU was idle: with the three processes on one CPU and none idle, the step's wall time is
the sum of the three. For the Python functions inside each process, sample it with py-spy
(``py-spy record -f raw --pid PID``) while this runs.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_graph import _graph, diag_values

TICK = os.sysconf("SC_CLK_TCK")


def process_cpu(pid: int) -> tuple[float, float]:
    """(user + system, user) CPU seconds of a process so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK, int(fields[11]) / TICK


def cpu_idle(cpu: int) -> tuple[float, float]:
    """(idle, all) seconds of one CPU so far."""
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith(f"cpu{cpu} "):
            values = [int(v) for v in line.split()[1:]]
            return values[3] / TICK, sum(values) / TICK
    raise ValueError(f"no CPU {cpu}")


def main() -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    from hopper_bringup.launcher import placement

    cpus = sys.argv[1] if len(sys.argv) > 1 else (placement("auto")[0] or "")
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 8.0
    one = int(cpus) if cpus.isdigit() else None
    g = _graph({}, cpus)
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")

        def sim_time() -> float:
            return float(diag_values(diags).get("sim_time", 0.0))

        assert g.spin_until(lambda: sim_time() > 0.5, timeout=60)
        pids = {p.name: p.popen.pid for p in g.procs}
        c0 = {n: process_cpu(p) for n, p in pids.items()}
        s0, t0 = sim_time(), time.monotonic()
        i0 = cpu_idle(one) if one is not None else None
        g.spin_until(lambda: False, timeout=seconds)
        n = len(diags)
        g.spin_until(lambda: len(diags) > n, timeout=3)
        c1 = {n: process_cpu(p) for n, p in pids.items()}
        s1, t1 = sim_time(), time.monotonic()
        i1 = cpu_idle(one) if one is not None else None
    finally:
        g.close()
    steps = (s1 - s0) * 1000.0
    where = f"on CPU {cpus}" if cpus else "where the kernel puts it"
    print(f"lockstep graph {where}: {steps / (t1 - t0):.0f} steps/s, "
          f"{1e6 * (t1 - t0) / steps:.0f} us of wall time a step")
    for name in pids:
        total, user = (1e6 * (b - a) / steps for a, b in zip(c0[name], c1[name]))
        print(f"  {name:10s} {total:4.0f} us CPU a step ({user:.0f} us user)")
    if i0 is not None and i1 is not None:
        print(f"  CPU {cpus} idle {100 * (i1[0] - i0[0]) / (i1[1] - i0[1]):.0f} % of the time")


if __name__ == "__main__":
    main()
