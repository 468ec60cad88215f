"""``./hopper design [CATALOG.yaml]``: the paper's component search on a catalog."""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

PAPER = ("brushed 80 W", "5 mm/rev", "4 kN/m")  # name prefixes of the paper's components


def default_catalog() -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory

        path = Path(get_package_share_directory("hopper_design")) / "config" / "catalog.yaml"
        if path.exists():
            return path
    except Exception:
        pass
    return Path(__file__).resolve().parents[1] / "config" / "catalog.yaml"


def add_subcommands(sub: argparse._SubParsersAction, default_config) -> None:
    """``design`` and ``sweep``; ``default_config()`` is the embedded configuration's path."""
    d = sub.add_parser("design", help="exhaustive motor x screw x spring search from a catalog")
    d.add_argument("catalog", nargs="?", help="catalog YAML (default: the shipped example)")
    d.add_argument("--out", help="folder for design.csv and design.png (default: ./design)")
    d.add_argument("--top", type=int, default=10, help="rows of the ranking to print")
    d.set_defaults(func=_design)
    w = sub.add_parser("sweep", help="sweep model/controller parameters: CSV and stability maps")
    w.add_argument("--grid", action="append", required=True, metavar="NAME=LO:HI:N",
                   help="an axis (repeat for more): NAME=LO:HI:N or NAME=V1,V2,...; NAME is "
                        "taubar, kp, kd or a model parameter")
    w.add_argument("--params", help="model and controller YAML (default: the embedded one)")
    w.add_argument("--drop-height", type=float, default=0.70, help="drop from rest [m]")
    w.add_argument("--duration", type=float, default=15.0, help="simulated s per point")
    w.add_argument("--workers", type=int, help="cores the compiled engine's threads use "
                                                "locally (default: all)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask distributed scheduler (tcp://host:8786) instead")
    w.add_argument("--out", default="sweep", help="folder for sweep.csv and sweep.png; a sweep "
                                                  "started again there resumes")
    w.set_defaults(func=lambda a: _sweep(a, default_config))


def _sweep(args: argparse.Namespace, default_config) -> int:
    from hopper_design.sweep import SweepError, bar, grid, heatmaps, parse_axis, run
    from hopper_sim.law_config import LawConfig
    from hopper_sim.params import load_yaml_section, params_from_yaml

    cfg = Path(args.params) if args.params else default_config()
    points = None
    try:
        axes = [parse_axis(a) for a in args.grid]
        points = grid(axes)
        params = params_from_yaml(cfg, "plant")
        ctrl = load_yaml_section(cfg, "controller")
        gains = LawConfig.from_section(ctrl)
        if args.duration <= 0:
            raise SweepError(f"--duration = {args.duration}: allowed range is (0, inf) s")
        if args.workers is not None and args.workers < 1:
            raise SweepError(f"--workers = {args.workers}: allowed range is [1, cores]")
        out = Path(args.out)
        res = run(points, out, params, gains, args.drop_height, args.duration, args.workers,
                  progress=bar, scheduler=args.scheduler)
    except (SweepError, ValueError, FileNotFoundError, OSError) as exc:
        print(f"hopper sweep: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: what is written stays, and the next run resumes there
        csv_path = Path(args.out) / "sweep.csv"
        try:  # whole lines, less the header (a torn last line is dropped on resume)
            with open(csv_path, "rb") as fh:
                lines = sum(block.count(b"\n") for block in iter(lambda: fh.read(1 << 20), b""))
            done = max(lines - 1, 0)
        except OSError:
            done = 0
        total = f" of the {len(points)}" if points is not None else ""
        print(f"\nhopper sweep: interrupted; {csv_path} holds {done}{total} points: the same "
              "command computes the rest", file=sys.stderr)
        return 130
    print(f"hopper sweep: {len(points)} points ({res.computed} computed now, "
          f"{res.rows - res.computed} from an earlier run in {out}), {args.duration} s each")
    print(f"stable cycles: {res.stable} of {res.rows}; settled runs: {res.settled}")
    if res.best is not None:
        best = res.best
        fl = lambda k: float(best[k])  # noqa: E731
        print("fastest settling stable point: " + ", ".join(
            f"{a} = {fl(a):g}" for a, _ in axes) + f" (max |Floquet| "
            f"{fl('max_floquet'):.3f}, apex {fl('apex_above_l0'):.4f} m above l0, "
            f"min hop height {fl('min_hop_height'):.4f} m)")
    if len(axes) >= 2:
        print(f"wrote {out}/sweep.csv and "
              f"{heatmaps(res.cells.values(), axes, out / 'sweep.png')}")
    else:
        print(f"wrote {out}/sweep.csv")
    return 0


def _design(args: argparse.Namespace) -> int:
    from hopper_design.catalog import CatalogError, load
    from hopper_design.search import best_per_motor, search

    path = Path(args.catalog) if args.catalog else default_catalog()
    try:
        cat = load(path)
    except (CatalogError, FileNotFoundError) as exc:
        print(f"hopper design: error: {exc}", file=sys.stderr)
        return 2
    cands = search(cat)
    op = cat.point
    n_lengths = sum(len(s.lengths) for s in cat.screws)
    print(f"hopper design: {path}: {len(cat.motors)} motors x {n_lengths} screw lengths x "
          f"{len(cat.springs)} springs = {len(cands)} combinations; one stance each at touchdown "
          f"{op.touchdown_velocity} m/s, taubar = {op.stall_torque_fraction} x stall torque, "
          f"body {op.body_mass_without_motor} kg + motor")
    head = (f"{'#':>3} {'energy J':>8} {'stance s':>8} {'travel/stroke mm':>16} "
            f"{'peak/P_max rpm':>15}  motor | screw, length | spring")
    print(head)
    for i, c in enumerate(cands[:args.top], start=1):
        print(_line(i, c))
    out = Path(args.out) if args.out else Path("design")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "design.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(cands[0].row()))
        w.writeheader()
        for c in cands:
            w.writerow(c.row())
    best = best_per_motor(cands)
    print("\nbest feasible combination per motor:")
    for i, c in enumerate(best.values(), start=1):
        print(_line(i, c))
    paper = [c for c in cands if c.screw.name.startswith(PAPER[1])
             and c.spring.name.startswith(PAPER[2]) and c.feasible]
    if paper:
        print(f"\nwith the paper's screw ({PAPER[1]}) and spring ({PAPER[2]}), shortest feasible "
              "screw:")
        seen = set()
        for c in sorted(paper, key=lambda c: (c.length.length, -c.energy)):
            if c.motor.name not in seen:
                seen.add(c.motor.name)
                print(_line(len(seen), c) + f"  (mean stance power {c.mean_power:.0f} W of "
                      f"{c.motor.peak_power:.0f} W peak)")
    _figure(cands, best, out / "design.png")
    print(f"\nwrote {out}/design.csv ({len(cands)} rows) and {out}/design.png")
    return 0


def _line(i: int, c) -> str:
    flag = "" if c.feasible else "  INFEASIBLE: travel > stroke"
    return (f"{i:>3} {c.energy:8.2f} {c.stance_time:8.3f} "
            f"{c.travel * 1e3:7.1f}/{c.length.stroke * 1e3:<8.0f} "
            f"{c.peak_speed * 60 / 6.283185:6.0f}/{c.motor.no_load_speed_rpm / 2:<8.0f} "
            f"{c.motor.name} | {c.screw.name}, {c.length.length:g} m | {c.spring.name}{flag}")


def _figure(cands, best, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.8))
    motors = [m.name for m in {c.motor.name: c.motor for c in cands}.values()]
    for k, name in enumerate(motors):
        mine = [c for c in cands if c.motor.name == name]
        ax[0].scatter([c.speed_fraction for c in mine if c.feasible],
                      [c.energy for c in mine if c.feasible], s=14, color=f"C{k}", label=name)
        ax[0].scatter([c.speed_fraction for c in mine if not c.feasible],
                      [c.energy for c in mine if not c.feasible], s=14, color=f"C{k}",
                      marker="x")
    ax[0].axvline(1.0, color="k", lw=0.7, ls="--")
    ax[0].set_xlabel("peak motor speed in stance / speed of peak power (omega_hat / 2)")
    ax[0].set_ylabel("energy added in stance [J]")
    ax[0].set_title("Every combination (x: nut travel exceeds the stroke)")
    ax[0].legend(fontsize=7)
    names = list(best)
    ax[1].barh(range(len(names)), [best[n].energy for n in names],
               color=[f"C{motors.index(n)}" for n in names])
    ax[1].set_yticks(range(len(names)), [f"{n}\n{best[n].screw.name}, {best[n].spring.name}"
                                         for n in names], fontsize=7)
    ax[1].invert_yaxis()
    ax[1].set_xlabel("energy added in stance [J]")
    ax[1].set_title("Best feasible combination per motor")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
