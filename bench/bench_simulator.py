"""Simulator benchmark: the exact hybrid simulator against plain solve_ivp (RK45, events,
rtol 1e-9) on the same 60 s of hopping, measured in the same process and run.

Run: ./hopper bench   (or: python bench/bench_simulator.py after sourcing the workspace)
"""

from __future__ import annotations

import time

from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import State
from hopper_sim.params import HopperParams
from hopper_sim.reference import paper_torque, simulate_reference

DURATION = 60.0


def main() -> None:
    prm, g = HopperParams(), LawConfig(taubar=1.0)
    x0 = State(0.70, 0.0, prm.p_min, 0.0)
    t_ref = float("inf")
    for _ in range(2):  # best of 2 for the baseline too: both sides get the quiet moment
        t0 = time.perf_counter()
        ref = simulate_reference(prm, x0, DURATION, paper_torque(prm, g.taubar, g.kp, g.kd),
                                 rtol=1e-9)
        t_ref = min(t_ref, time.perf_counter() - t0)
    best = float("inf")
    for _ in range(3):
        sim = HybridSimulator(prm, TorqueLaw.paper(prm, g.taubar, g.kp, g.kd, p_ref=prm.p_min))
        sim.reset(x0)
        t0 = time.perf_counter()
        sim.advance(DURATION)
        best = min(best, time.perf_counter() - t0)
    apex_ref = [x.z for _, k, x in ref.events if k == "apex"]
    apex_sim = [e.after.z for e in sim.events if e.kind == "apex"]
    n = min(len(apex_ref), len(apex_sim))
    diff = max(abs(a - b) for a, b in zip(apex_ref[:n], apex_sim[:n]))
    print(f"simulated {DURATION:.0f} s, {sim.hops} hops, {len(sim.events)} events")
    print(f"solve_ivp RK45 rtol 1e-9 baseline: {t_ref:.3f} s wall, best of 2 "
          f"({ref.rhs_calls} rhs calls)")
    print(f"hopper_sim exact simulator:        {best:.4f} s wall (best of 3)")
    print(f"speed ratio: {t_ref / best:.1f}x (target >= 100x)")
    print(f"largest apex-height difference over {n} apexes: {diff:.2e} m (target <= 1e-5 m)")
    print(f"apex counts: baseline {len(apex_ref)}, simulator {len(apex_sim)}")
    # the plant node's step: a new held torque every 1 ms period
    held, step_best = HybridSimulator(prm), float("inf")
    for _ in range(3):
        held.reset(x0)
        t0 = time.perf_counter()
        for k in range(20_000):
            held.set_input(0.8 if k % 400 < 150 else 0.0)
            held.advance(1e-3)
            held.applied_torque()
        step_best = min(step_best, time.perf_counter() - t0)
    print("plant step (set_input, advance 1 ms, applied_torque): "
          f"{step_best / 20_000 * 1e6:.1f} us (best of 3 x 20,000)")


if __name__ == "__main__":
    main()
