"""``./hopper compare BAG`` and ``./hopper identify BAG``: the model against a recorded run."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from hopper_sim.params import ParameterError, params_from_yaml

ALIASES = {"Fp": "F_p", "Fz": "F_z", "Fa": "F_a", "Fn": "F_a", "F_n": "F_a"}


def add_subcommands(sub: argparse._SubParsersAction, default_config) -> None:
    c = sub.add_parser("compare", help="replay a bag's torque through the model, per-hop errors")
    c.add_argument("bag", help="rosbag2 directory or .mcap file")
    c.add_argument("--params", help="model YAML (default: the embedded configuration)")
    c.add_argument("--out", help="output folder (default: <bag>_compare)")
    c.set_defaults(func=lambda a: _compare(a, default_config))
    i = sub.add_parser("identify", help="fit friction and damping (or others) to a bag")
    i.add_argument("bag", help="rosbag2 directory or .mcap file")
    i.add_argument("--fit", default="F_p,F_z,F_a,c",
                   help="comma-separated model parameters to fit (default: F_p,F_z,F_a,c; "
                        "Fp, Fz, Fa are accepted)")
    i.add_argument("--params", help="model YAML the fit starts from and writes back into "
                                    "(default: the embedded configuration)")
    i.add_argument("--out", help="identified configuration YAML (default: <bag>_identified.yaml)")
    i.add_argument("--max-hops", type=int, default=30,
                   help="fit the first N complete hops (default: 30, every hop of a 12 s run; "
                        "more narrow the intervals and cost time linearly: on 2 cores about "
                        "0.1-0.3 s per hop, with three starts)")
    i.add_argument("--workers", type=int, help="local processes (default: up to 4 cores)")
    i.add_argument("--starts", type=int,
                   help="fits at most (default: 3, range 1-16): from the --params values, and "
                        "from the best of 32 other starting points within 4x of them that "
                        "replay closer to the bag; the fit with the smallest residual wins")
    i.set_defaults(func=lambda a: _identify(a, default_config))


def _load(args: argparse.Namespace, default_config):
    from hopper_ident.replay import from_bag

    cfg = Path(args.params) if args.params else default_config()
    params = params_from_yaml(cfg, "plant")
    rec = from_bag(args.bag)
    if rec.lacks:
        print(f"note: {args.bag}: {rec.lacks}; the hops where it did are left out",
              file=sys.stderr)
    if rec.plant == "simulation":
        differ = [f"{k} = {v:g} (model {getattr(params, k):g})"
                  for k, v in rec.bag_params.as_dict().items()
                  if not math.isclose(v, getattr(params, k), rel_tol=1e-9, abs_tol=1e-12)]
        if differ:
            print("note: the simulator that recorded this bag used " + ", ".join(differ),
                  file=sys.stderr)
    return cfg, params, rec


def _no_bag(args: argparse.Namespace) -> bool:
    """Said and True when the bag is not there: before the fit's and the figures' imports
    (about a second), so that a mistyped path is answered at once."""
    from hopper_bag.repair import BagError, find_mcap

    try:
        find_mcap(Path(args.bag))
    except BagError as exc:
        print(f"hopper {args.command}: error: {exc}", file=sys.stderr)
        return True
    return False


def _compare(args: argparse.Namespace, default_config) -> int:
    if _no_bag(args):
        return 2
    from hopper_bag.repair import BagError
    from hopper_ident.analysis import AnalysisError
    from hopper_ident.compare import compare

    out = Path(args.out) if args.out else Path(str(Path(args.bag)) + "_compare")
    try:
        cfg, params, rec = _load(args, default_config)
        res = compare(rec, params, out)
    except (AnalysisError, BagError, FileNotFoundError) as exc:
        print(f"hopper compare: error: {exc}", file=sys.stderr)
        return 2
    run, per = res["run"]["errors"], {e.hop: e for e in res["per_hop"]["errors"]}
    print(f"hopper compare: {args.bag} ({rec.plant}, {rec.duration:.2f} s, "
          f"{'actuated' if res['actuated'] else 'unactuated'}) against the model of {cfg}")
    print(f"{'hop':>4} {'apex meas':>9} {'run':>8} {'per hop':>8} {'stance':>7} {'run':>7} "
          f"{'per hop':>7} {'v_td':>7} {'run':>7} {'per hop':>7}")
    print(f"{'':>4} {'m':>9} {'error mm':>8} {'error mm':>8} {'s':>7} {'err ms':>7} "
          f"{'err ms':>7} {'m/s':>7} {'err':>7} {'err':>7}")
    for e in run:
        p = per.get(e.hop)
        pa = f"{p.apex_error * 1e3:8.2f}" if p else f"{'-':>8}"
        ps = f"{p.stance_error * 1e3:7.1f}" if p else f"{'-':>7}"
        pv = f"{p.v_td_error:7.3f}" if p else f"{'-':>7}"
        print(f"{e.hop:>4} {e.apex_measured:9.4f} {e.apex_error * 1e3:8.2f} {pa} "
              f"{e.stance_measured:7.3f} {e.stance_error * 1e3:7.1f} {ps} "
              f"{e.v_td_measured:7.3f} {e.v_td_error:7.3f} {pv}")
    if res["lag"]:
        print(f"the torque acts {res['lag']} sample(s) after the sample that reports it "
              "(best fit of the replay; a driver sends it after the sample it answers)")
    drift = next((e.hop for e in run if abs(e.apex_error) > 0.005), None)
    for key, label in (("run", "from the first samples"), ("per_hop", "restarted every apex")):
        errs = res[key]["errors"]
        worst = max((abs(e.apex_error) for e in errs), default=float("nan"))
        print(f"model {label}: body height RMS error {res[key]['rms_z'] * 1e3:.2f} mm, largest "
              f"apex error {worst * 1e3:.2f} mm over {len(errs)} hops")
    if drift is not None:
        print(f"the open-loop run replay drifts past 5 mm at hop {drift}: the recorded torque is "
              "played in by time, without the feedback that kept the real hops regular")
    print(f"wrote {res['figure']} and {out}/hop_errors_run.csv, hop_errors_per_hop.csv")
    return 0


def _identify(args: argparse.Namespace, default_config) -> int:
    if _no_bag(args):
        return 2
    from hopper_bag.repair import BagError
    from hopper_ident.analysis import AnalysisError
    from hopper_ident.identify import MAX_NFEV, IdentifyError, check_names, identify
    from hopper_ident.report import before_after_figure, write_yaml

    try:
        names = check_names([ALIASES.get(n.strip(), n.strip()) for n in args.fit.split(",")
                             if n.strip()])
        cfg, params, rec = _load(args, default_config)
        t0 = time.monotonic()

        def progress(n: int) -> None:
            if n % 25 == 0:
                print(f"  ... {n} model evaluations, {time.monotonic() - t0:.0f} s",
                      file=sys.stderr, flush=True)

        fit = identify(rec, params, names, workers=args.workers, max_hops=args.max_hops,
                       progress=progress,
                       **({} if args.starts is None else {"starts": args.starts}))
    except (AnalysisError, BagError, IdentifyError, ParameterError, FileNotFoundError) as exc:
        print(f"hopper identify: error: {exc}", file=sys.stderr)
        return 2
    stem = str(Path(args.bag)).rstrip("/")
    out = Path(args.out) if args.out else Path(stem + "_identified.yaml")
    print(f"hopper identify: {args.bag} ({rec.plant}), {fit.hops} hops, {fit.samples} samples, "
          f"{fit.evaluations} model evaluations in {time.monotonic() - t0:.0f} s; start: {cfg}")
    if fit.lag:
        print(f"the torque acts {fit.lag} sample(s) after the sample that reports it (z RMS by "
              "lag: " + ", ".join(f"{k}: {v * 1e3:.2f} mm" for k, v in fit.lag_errors.items())
              + ")")
    reported = rec.bag_params.as_dict() if rec.plant == "simulation" else {}
    print(f"{'param':>6} {'start':>9} {'estimate':>10} {'95% interval':>23} {'dz +10%':>8} "
          f"{'dp +10%':>8}" + (f" {'recorded by the simulator':>26}" if reported else ""))
    print(f"{'':>6} {'':>9} {'':>10} {'':>23} {'um RMS':>8} {'um RMS':>8}")
    for n in names:
        lo, hi = fit.ci95[n]
        sz, sp = fit.sensitivity[n]
        line = (f"{n:>6} {fit.start[n]:9.4g} {fit.estimate[n]:10.5g} "
                f"[{lo:10.5g}, {hi:10.5g}] {sz * 1e6:8.1f} {sp * 1e6:8.2f}")
        if reported:
            line += f" {reported[n]:26.5g}"
        print(line)
    print(f"the residuals are correlated over {fit.correlation_time:.1f} samples: the "
          f"intervals are {math.sqrt(fit.correlation_time):.1f}x those of independent errors")
    if len(fit.tried) > 1:
        print(f"fitted from {len(fit.tried)} starts (z, p residual RMS at the end):")
        for begin, (rz, rp) in fit.tried:
            print("  " + ", ".join(f"{n} {v:.4g}" for n, v in begin.items())
                  + f": {rz * 1e3:.4f} mm, {rp * 1e3:.5f} mm"
                  + ("  <- kept" if (rz, rp) == fit.rms_after else ""))
    if fit.exhausted:
        print(f"note: {fit.exhausted} of the kept fit's 2 passes stopped at {MAX_NFEV} "
              "evaluations before the solver's tolerances held: the estimates may not be at "
              "the minimum yet")
    for n, why in fit.not_identifiable.items():
        print(f"not identifiable from this run: {n}: {why}")
    (zb, pb), (za, pa) = fit.rms_before, fit.rms_after
    print(f"residual RMS: body height {zb * 1e3:.3f} -> {za * 1e3:.4f} mm, actuator length "
          f"{pb * 1e3:.4f} -> {pa * 1e3:.5f} mm")
    if len(names) > 1:
        corr = np.round(fit.correlation, 3)
        print("correlation of the estimates: " + "; ".join(
            f"{a}-{b} {corr[i, j]:+.3f}" for i, a in enumerate(names)
            for j, b in enumerate(names) if j > i))
    write_yaml(out, cfg, fit, args.bag)
    fig = before_after_figure(rec, params, fit, out.with_suffix(".png"))
    print(f"wrote {out} (load it with --params) and {fig}")
    return 0
