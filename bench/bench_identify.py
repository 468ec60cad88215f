"""Identification benchmark: the README's case (an 8 s simulator run with F_p 3.5, F_z 2.5,
F_a 1.0, c 8.0, fitted from Table 1's values, 4 hops), made in-process the way the plant node
records it, fitted in interleaved rounds of the same run by

- the batch path (`identify`: every Jacobian's replays one batch on the compiled engine);
- the stepwise path on the same solver (`identify(stepwise=True)`: each hop replayed on the
  single-run simulator, the hops over as many local processes as the engine has threads):
  the same fit evaluated the old way, which must give the same estimates;
- the path before (the stepwise replays, and the solver's LSMR steps with SciPy's damping
  term, ``BEFORE``), which is what ``./hopper identify`` did before the batch.

The stepwise paths run in a process of their own (their pools forked from it, not from the
process that times the batch). Prints the medians, the ratios (the target is against the path
before), the estimates' differences, each fit's residual and how many of its passes ran out of
evaluations.

``--converged`` instead fits the same bag on the batch path with both solvers (exact steps and
damped LSMR steps), each once as ``./hopper identify`` stops it and once run on to tolerances
of 1e-12 with ten times the evaluations, and prints how far apart the estimates end: how
closely this bag and model fix them, whatever the solver's path.

Run: python bench/bench_identify.py [rounds]   |   python bench/bench_identify.py --converged
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numba

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src" / "hopper_ident" / "test"))
from baseline import forking, server
from ident_synth import make_run

import hopper_ident.identify as ident
from hopper_ident.identify import DEFAULT_FIT, identify
from hopper_ident.replay import from_run
from hopper_sim.params import HopperParams

TARGET = 20.0
# the solver's steps and the first pass's cost tolerance before the batch
BEFORE = ({"tr_solver": "lsmr", "tr_options": {}}, 1e-8)
TRUE = HopperParams(F_p=3.5, F_z=2.5, F_a=1.0, c=8.0)


def _bag():
    """The 8 s run as the plant node records it, with the engine compiled (or loaded)."""
    run, _ = make_run(TRUE, 8.0)
    rec = from_run(run, "bench")
    identify(rec, HopperParams(), DEFAULT_FIT, max_hops=3)
    return rec


def _stepwise_server(conn, rec, threads: int) -> None:
    """The stepwise fits on request, in a process of its own: the solver's options in, (seconds,
    fit) out, until None comes (:mod:`baseline`)."""
    forking()
    identify(rec, HopperParams(), DEFAULT_FIT, max_hops=3, stepwise=True, workers=threads)
    conn.send("ready")
    while (options := conn.recv()) is not None:
        ident.SOLVER, ident.WEIGHTS_FTOL = options
        t0 = time.perf_counter()
        fit = identify(rec, HopperParams(), DEFAULT_FIT, max_hops=4, stepwise=True,
                       workers=threads)
        conn.send((time.perf_counter() - t0, fit))


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    rec = _bag()
    threads = numba.get_num_threads()
    solver = (dict(ident.SOLVER), ident.WEIGHTS_FTOL)
    paths = {"batch": (False, solver), f"stepwise, {threads} processes": (True, solver),
             f"before (stepwise, damped LSMR), {threads} processes": (True, BEFORE)}
    times: dict[str, list[float]] = {name: [] for name in paths}
    fits = {}
    # the stepwise paths in a process of their own (baseline.py): this one is never forked
    with server(_stepwise_server, rec, threads) as conn:
        for _ in range(rounds):
            for name, (stepwise, options) in paths.items():
                if stepwise:
                    conn.send(options)
                    seconds, fits[name] = conn.recv()
                    times[name].append(seconds)
                    continue
                ident.SOLVER, ident.WEIGHTS_FTOL = options
                t0 = time.perf_counter()
                fits[name] = identify(rec, HopperParams(), DEFAULT_FIT, max_hops=4,
                                      workers=threads)
                times[name].append(time.perf_counter() - t0)
    ident.SOLVER, ident.WEIGHTS_FTOL = solver
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"identification of {', '.join(DEFAULT_FIT)} from an 8 s run, 4 hops, {rounds} "
          "interleaved rounds; medians:")
    for name, v in times.items():
        f = fits[name]
        print(f"  {name}: {med[name]:.2f} s (rounds: {', '.join(f'{x:.2f}' for x in v)}; "
              f"{f.evaluations} model evaluations; residual RMS z {f.rms_after[0] * 1e6:.5f} um, "
              f"p {f.rms_after[1] * 1e6:.5f} um; "
              f"{f.exhausted} of 2 passes out of evaluations)")
    same, before = list(paths)[1:]
    for name in (before, same):
        ratio = med[name] / med["batch"]
        line = f"  batch vs {name}: {ratio:.1f}x"
        if name == before:  # the target is against the path before
            line += f"; target {TARGET:.0f}x: " + (
                "met" if ratio >= TARGET else f"NOT met (by {TARGET / ratio:.2f}x)")
        print(line)
    a = fits["batch"].estimate
    print(f"  estimates: {', '.join(f'{k} {v:.6g}' for k, v in a.items())}")
    for name in (same, before):
        b = fits[name].estimate
        worst = max(abs(a[k] - b[k]) / abs(b[k]) for k in a)
        print(f"  largest relative difference from {name}: {worst:.1e}")


def converged() -> None:
    import scipy.optimize

    rec = _bag()
    solver, nfev = (dict(ident.SOLVER), ident.WEIGHTS_FTOL), ident.MAX_NFEV
    tight: dict = {}
    plain = scipy.optimize.least_squares

    def least_squares(*args, **kwargs):  # the fit's own call, its tolerances overridden
        return plain(*args, **{**kwargs, **tight})

    ident.least_squares = least_squares
    fits = {}
    try:
        for name, options in (("exact", solver), ("damped LSMR", BEFORE)):
            for run_on in (False, True):
                ident.SOLVER, ident.WEIGHTS_FTOL = options
                ident.MAX_NFEV = 10 * nfev if run_on else nfev
                tight.clear()
                if run_on:
                    tight.update(xtol=1e-12, ftol=1e-12, gtol=1e-12)
                label = f"{name}, " + ("to tolerances of 1e-12" if run_on else "as it stops")
                t0 = time.perf_counter()
                f = identify(rec, HopperParams(), DEFAULT_FIT, max_hops=4)
                fits[label] = f.estimate
                print(f"  {label}: {time.perf_counter() - t0:.2f} s, {f.evaluations} model "
                      f"evaluations, {f.exhausted} of 2 passes out of evaluations; "
                      + ", ".join(f"{k} {v:.9g}" for k, v in f.estimate.items()), flush=True)
    finally:
        ident.least_squares = plain
        (ident.SOLVER, ident.WEIGHTS_FTOL), ident.MAX_NFEV = solver, nfev
    ref = "exact, to tolerances of 1e-12"
    for label, est in fits.items():
        if label != ref:
            worst = max(abs(est[k] - fits[ref][k]) / abs(fits[ref][k]) for k in est)
            print(f"  largest relative difference of '{label}' from '{ref}': {worst:.1e}")


if __name__ == "__main__":
    if sys.argv[1:] == ["--converged"]:
        converged()
    else:
        main()
