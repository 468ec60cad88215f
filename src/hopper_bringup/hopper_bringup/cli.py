"""``./hopper``: the project's command line (simulate, run, ...)."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import signal
import sys
from pathlib import Path

from hopper_bringup.config import default_config
from hopper_sim.law_config import LawConfig
from hopper_sim.model import ModelError
from hopper_sim.params import HopperParams, ParameterError, load_yaml_section, params_from_yaml


def _model_and_gains(args: argparse.Namespace) -> tuple[Path, HopperParams, LawConfig]:
    """Model parameters and the paper law's gains: the YAML, overridden by the flags."""
    cfg = Path(args.params) if args.params else default_config()
    if args.params and not cfg.is_file():
        raise ParameterError(f"--params {args.params}: no such parameter file")
    params = params_from_yaml(cfg, "plant") if cfg.exists() else HopperParams()
    ctrl = load_yaml_section(cfg, "controller") if cfg.exists() else {}
    gains = LawConfig.from_section(ctrl, taubar=args.taubar, kp=args.kp, kd=args.kd)
    gains.check(params)
    return cfg, params, gains


def _simulate(args: argparse.Namespace) -> int:
    from hopper_sim.simulate import simulate_paper, steady_state  # the engine: when used

    cfg, params, gains = _model_and_gains(args)
    plant = load_yaml_section(cfg, "plant") if cfg.exists() else {}
    drop = args.drop_height if args.drop_height is not None else float(
        plant.get("drop_height", 0.70))
    rows, sim = simulate_paper(params, gains, drop, args.duration)
    if args.json:
        for row in rows:
            print(json.dumps({k: float(v) if k != "hop" else int(v)
                              for k, v in row.as_dict().items()}))
        return 0
    print(f"hopper simulate: taubar {gains.taubar} Nm, kp {gains.kp} Nm/m, kd {gains.kd} Nms/m, "
          f"drop from {drop} m, {args.duration} s (model: {cfg})")
    head = (f"{'hop':>4} {'t_td':>7} {'v_td':>7} {'v_lo':>6} {'stance':>7} {'flight':>7} "
            f"{'apex-l0':>8} {'E_motor':>8} {'P_mean':>7} {'P_peak':>7} {'tau_pk':>6} "
            f"{'loss_td':>7} {'loss_lo':>7}")
    print(head)
    print(f"{'':>4} {'s':>7} {'m/s':>7} {'m/s':>6} {'s':>7} {'s':>7} {'m':>8} {'J':>8} "
          f"{'W':>7} {'W':>7} {'Nm':>6} {'J':>7} {'J':>7}")
    for r in rows:
        print(f"{r.hop:>4} {r.t_touchdown:7.3f} {r.touchdown_velocity:7.3f} "
              f"{r.liftoff_velocity:6.3f} {r.stance_duration:7.4f} {r.flight_duration:7.4f} "
              f"{r.apex_height - params.l0:8.4f} {r.motor_energy:8.3f} "
              f"{r.mean_stance_power:7.1f} {r.peak_power:7.1f} {r.peak_torque:6.3f} "
              f"{r.touchdown_loss:7.3f} {r.liftoff_loss:7.3f}")
    led = sim.ledger
    print(f"\nhops completed: {len(rows)}; steady (last 5 apexes within 1 mm): "
          f"{'yes' if steady_state(rows) else 'no'}")
    if rows:
        r = rows[-1]
        print(f"last hop: apex {r.apex_height - params.l0:.4f} m above l0, stance "
              f"{r.stance_duration:.4f} s, motor energy {r.motor_energy:.2f} J, mean stance "
              f"power {r.mean_stance_power:.1f} W, touchdown loss {r.touchdown_loss:.3f} J")
    print(f"energy ledger: motor work {led.motor_work:.3f} J, losses {led.losses():.3f} J, "
          f"balance error {led.balance(sim.energy()):.2e} J")
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from hopper_bag.repair import BagError
    from hopper_ident.analysis import AnalysisError, analyse

    out = Path(args.out) if args.out else Path(args.bag).with_name(Path(args.bag).name +
                                                                   "_analysis")
    try:
        res = analyse(args.bag, out)
    except (AnalysisError, BagError, FileNotFoundError) as exc:
        print(f"hopper analyze: error: {exc}", file=sys.stderr)
        return 2
    hops = res["hops"]
    l0 = res["l0"]
    print(f"{'hop':>4} {'t_td':>7} {'v_td':>7} {'v_lo':>6} {'stance':>7} {'flight':>7} "
          f"{'apex-l0':>8} {'E':>7} {'P_mean':>7} {'P_peak':>7} {'tau_pk':>6}")
    for h in hops:
        print(f"{h.hop:>4} {h.t_touchdown:7.3f} {h.touchdown_velocity:7.3f} "
              f"{h.liftoff_velocity:6.3f} {h.stance_duration:7.3f} {h.flight_duration:7.3f} "
              f"{h.apex_height - l0:8.4f} {h.motor_energy:7.2f} {h.mean_stance_power:7.1f} "
              f"{h.peak_power:7.1f} {h.peak_torque:6.2f}")
    if res["comparison"]:
        worst = max(abs(c["apex_diff"]) for c in res["comparison"])
        worst_e = max(abs(c["energy_diff"]) for c in res["comparison"])
        print(f"against the controller's summaries ({len(res['comparison'])} hops): apex within "
              f"{worst * 1e3:.2f} mm, stance energy within {worst_e:.3f} J")
    if res["lacks"]:
        print(f"warning: {args.bag}: {res['lacks']}; the periods it lacks count as gaps",
              file=sys.stderr)
    if res["gaps"]:
        suspect = [h.hop for h in hops if h.gaps]
        print(f"warning: the bag lost sensor samples in {len(res['gaps'])} places (first at "
              f"t = {res['gaps'][0][0]:.3f} s); hops {suspect} contain a gap (column gaps in "
              f"hops.csv) and their figures are not exact", file=sys.stderr)
    print(f"wrote {out}/hops.csv, {len(res['figures'])} figures and {out}/index.html")
    return 0


def _bag(args: argparse.Namespace) -> int:
    from hopper_bag.repair import BagError, repair

    try:
        counts = repair(args.bag)
    except (BagError, FileNotFoundError) as exc:
        print(f"hopper bag repair: error: {exc}", file=sys.stderr)
        return 2
    if counts is None:
        print(f"hopper bag repair: {args.bag}: complete (it reads to its end, and its "
              "metadata.yaml is there): left as it is")
        return 0
    total = sum(counts.values())
    print(f"hopper bag repair: {args.bag}: {total} messages recovered")
    for topic, n in counts.items():
        print(f"  {topic}: {n}")
    return 0


def _stability(args: argparse.Namespace) -> int:
    import numpy as np

    from hopper_sim.hybrid import TorqueLaw
    from hopper_sim.stability import ReturnMap, cycle_for_paper_law

    _cfg, params, gains = _model_and_gains(args)
    r = cycle_for_paper_law(params, gains.taubar, gains.kp, gains.kd)
    zd, p, pd = r.fixed_point
    mags = np.abs(r.multipliers)
    print(f"hopper stability: paper law, taubar {gains.taubar} Nm, kp {gains.kp}, kd {gains.kd}")
    print(f"fixed point of the touchdown map: zdot {zd:.6f} m/s, p {p * 1e3:.4f} mm, "
          f"pdot {pd * 1e3:.4f} mm/s (residual {r.residual:.1e}, {r.iterations} Newton steps)")
    print(f"apex of the cycle: {r.apex_height - params.l0:.5f} m above l0")
    print("Floquet multipliers: " + ", ".join(f"{m:.5g}" for m in r.multipliers)
          + f"  (largest |.| {mags.max():.5f})")
    print(f"limit cycle: {'STABLE' if r.stable else 'UNSTABLE'}; a perturbation shrinks by "
          f"{mags.max():.3f} per hop, to 1 % in {np.log(0.01) / np.log(mags.max()):.0f} hops"
          if r.stable else f"limit cycle: UNSTABLE (largest multiplier {mags.max():.3f})")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        pmap = ReturnMap(params, TorqueLaw.paper(params, gains.taubar, gains.kp, gains.kd,
                                                 p_ref=params.p_min))
        v = np.linspace(zd * 1.35, zd * 0.65, 41)
        nxt = [pmap(np.array([x, p, pd]))[0] for x in v]
        w = r.fixed_point + np.array([0.3 * zd, 0.0, 0.0])
        cob = [w[0]]
        for _ in range(12):
            w = pmap(w)
            cob.append(w[0])
        fig, ax = plt.subplots(figsize=(6, 5.5))
        ax.plot(-v, [-x for x in nxt], label="return map (p, pdot at the fixed point)")
        ax.plot(-v, -v, "k--", lw=0.8, label="identity")
        cx, cy = [-cob[0]], [-cob[0]]
        for a, b in zip(cob, cob[1:]):  # cobweb: up to the map, across to the identity
            cx += [-a, -b]
            cy += [-b, -b]
        ax.plot(cx, cy, color="C1", lw=0.8, label="hops from a perturbed start")
        ax.plot([-zd], [-zd], "o", color="C3", label=f"fixed point, |lambda|max {mags.max():.3f}")
        ax.set_xlabel("touchdown speed of hop j, -zdot_j [m/s]")
        ax.set_ylabel("touchdown speed of hop j+1 [m/s]")
        ax.set_title(f"Touchdown return map, paper law taubar {gains.taubar} Nm")
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"plot: {args.plot}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hopper", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="run the paper's controller on the model, no ROS graph")
    s.add_argument("--taubar", type=float, help="stance torque level [Nm], 0 <= taubar < 1.78")
    s.add_argument("--kp", type=float, help="flight PD stiffness on p [Nm/m]")
    s.add_argument("--kd", type=float, help="flight PD damping on pdot [Nms/m]")
    s.add_argument("--drop-height", type=float, help="drop from rest at this body height [m]")
    s.add_argument("--duration", type=float, default=10.0, help="simulated time [s]")
    s.add_argument("--params", help="parameter YAML (default: the embedded configuration)")
    s.add_argument("--json", action="store_true", help="one JSON object per completed hop")
    s.set_defaults(func=_simulate)
    st = sub.add_parser("stability", help="fixed point and Floquet multipliers of the cycle")
    st.add_argument("--taubar", type=float, help="stance torque level [Nm]")
    st.add_argument("--kp", type=float, help="flight PD stiffness [Nm/m]")
    st.add_argument("--kd", type=float, help="flight PD damping [Nms/m]")
    st.add_argument("--params", help="parameter YAML (default: the embedded configuration)")
    st.add_argument("--plot", help="write the return map with its fixed point to this PNG")
    st.set_defaults(func=_stability)
    an = sub.add_parser("analyze", help="per-hop table and figures from a recorded bag")
    an.add_argument("bag", help="rosbag2 directory or .mcap file")
    an.add_argument("--out", help="output folder (default: <bag>_analysis)")
    an.set_defaults(func=_analyze)
    b = sub.add_parser("bag", help="bag tools: repair DIR (recover a killed recording)")
    b.add_argument("action", choices=["repair"])
    b.add_argument("bag", help="rosbag2 directory")
    b.set_defaults(func=_bag)
    for module, names in (("hopper_design.cli", ("design", "sweep")),
                          ("hopper_ident.cli", ("compare", "identify"))):
        try:
            importlib.import_module(module).add_subcommands(sub, default_config)
        except ImportError as exc:  # not built yet
            for name in names:
                sub.add_parser(name, help=f"unavailable: {exc}")
    try:
        from hopper_bringup import launcher

        launcher.add_subcommands(sub)
    except ImportError as exc:  # the graph needs the built workspace
        sub.add_parser("run", help=f"unavailable: {exc}")
    return ap


def main(argv: list[str] | None = None) -> int:
    from hopper_runtime.node import stacks_on_signal

    stacks_on_signal()  # as in the nodes: a ``hopper`` that seems stuck can be asked where
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ParameterError, ModelError, FileNotFoundError) as exc:
        print(f"hopper {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C (run and sweep say more, and return themselves)
        print(f"\nhopper {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (./hopper simulate | head): nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's exit flushes stdout again
        return 128 + signal.SIGPIPE  # as a shell reports a command that SIGPIPE ended


if __name__ == "__main__":
    sys.exit(main())
