"""Hardware driver against the emulated ODrive (run: ./hopper bench, or
python bench/bench_driver.py [seconds]).

1. Baseline: the raw protocol rate over the same pty, one process, no ROS: how many
   'f 0' + 'f 1' + 'c 0' exchanges per second the emulator answers.
2. The driver node in the graph (driver, estimator, controller, armed, hopping): its achieved
   control rate (sensor samples per second, from its /diagnostics) and the sample -> command
   latency; the ratio to the baseline is printed.
Target: at least 500 Hz.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))

from graph_harness import Graph
from test_hardware_graph import _diag, _driver_graph, _emulator, _states, _stop


def raw_rate(link: Path, seconds: float) -> float:
    from hopper_hw.motor import ODriveAscii, SerialLink

    dev = ODriveAscii(SerialLink(str(link)))
    dev.open()
    n, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < seconds:
        dev.read()
        dev.set_torque(0.0)
        n += 1
    dev.close()
    return n / (time.monotonic() - t0)


def driver_rate(link: Path, seconds: float) -> dict:
    from diagnostic_msgs.msg import DiagnosticArray

    g = Graph(Path(tempfile.mkdtemp(prefix="hopper-bench-drv-")))
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")
        _driver_graph(g, link, diags)
        assert g.spin_until(lambda: "armed" in _states(diags), timeout=60)
        g.spin_until(lambda: False, timeout=2.0)
        start = _diag(diags)
        t0 = time.monotonic()
        g.spin_until(lambda: False, timeout=seconds)
        n = len(diags)
        g.spin_until(lambda: len(diags) > n, timeout=3)
        end = _diag(diags)
        end["rate_run"] = (int(end["samples"]) - int(start["samples"])) / (time.monotonic() - t0)
        return end
    finally:
        g.close()


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    tmp = Path(tempfile.mkdtemp(prefix="hopper-bench-emu-"))
    emu, link = _emulator(tmp)
    try:
        base = raw_rate(link, 3.0)
    finally:
        _stop(emu)
    emu, link = _emulator(tmp)  # a fresh device: the body is held until the driver arms it
    try:
        d = driver_rate(link, seconds)
    finally:
        _stop(emu)
    print(f"raw protocol over the pty (f 0, f 1, c 0 per exchange): {base:.0f} exchanges/s")
    print(f"driver in the graph: {d['rate_run']:.0f} samples/s over {seconds:.0f} s "
          f"(target >= 500 Hz) = {d['rate_run'] / base:.2f} of the raw rate; sample -> command "
          f"latency p50 {d.get('latency_p50_ms', '?')} ms, p99 {d.get('latency_p99_ms', '?')} "
          f"ms; lost replies {d['lost_replies']}, bad replies {d['bad_replies']}, host "
          f"timeouts {d['timeouts']}, state {d['state']}")


if __name__ == "__main__":
    main()
