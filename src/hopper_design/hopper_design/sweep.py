"""Sweeps of the paper's law over model and controller parameters, with the stability of each
point's hopping cycle. Resumable: every finished point is one complete CSV line, and a sweep
started again over the same folder computes only the points that are not there yet.
"""

from __future__ import annotations

import csv
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import MODEL_KEYS, HopperParams, ParameterError
from hopper_sim.simulate import simulate_paper, steady_state
from hopper_sim.stability import NoCycleError, cycle_for_paper_law

GAIN_KEYS = ("taubar", "kp", "kd")
METRICS = ("settled", "apex_above_l0", "stance_time", "energy_per_hop", "mean_stance_power",
           "max_floquet", "stable", "return_time", "min_hop_height", "status")
RETURN_TOL = (0.5e-3, 5e-3)  # m, m/s: the nut is back at its stop within these


class SweepError(ValueError):
    """A bad sweep request; the message says which part."""


def parse_axis(text: str) -> tuple[str, np.ndarray]:
    """``name=lo:hi:n`` (n points, ends included) or ``name=v1,v2,...``."""
    if "=" not in text:
        raise SweepError(f"--grid {text!r}: expected NAME=LO:HI:N or NAME=V1,V2,...")
    name, spec = text.split("=", 1)
    name = name.strip()
    if name not in GAIN_KEYS and name not in MODEL_KEYS:
        raise SweepError(f"--grid {name}: unknown parameter; sweepable: "
                         f"{', '.join(GAIN_KEYS)}, {', '.join(sorted(MODEL_KEYS))}")
    try:
        if ":" in spec:
            lo, hi, n = spec.split(":")
            if int(n) < 1:
                raise ValueError
            values = np.linspace(float(lo), float(hi), int(n))
        else:
            values = np.array([float(v) for v in spec.split(",")])
    except ValueError as exc:
        raise SweepError(f"--grid {text!r}: expected NAME=LO:HI:N (N >= 1) or "
                         "NAME=V1,V2,...") from exc
    return name, values


def grid(axes: list[tuple[str, np.ndarray]]) -> list[dict[str, float]]:
    names = [a[0] for a in axes]
    if len(set(names)) != len(names):
        raise SweepError(f"--grid: each parameter once (got {', '.join(names)})")
    mesh = np.meshgrid(*[a[1] for a in axes], indexing="ij")
    return [dict(zip(names, (float(m.flat[i]) for m in mesh))) for i in range(mesh[0].size)]


def key(point: dict[str, float]) -> str:
    return ";".join(f"{k}={v!r}" for k, v in sorted(point.items()))


def return_time(params: HopperParams, gains: LawConfig, p: float, pdot: float) -> float:
    """Time [s] the flight PD needs to bring the nut from its liftoff state back to its stop."""
    law = TorqueLaw.paper(params, gains.taubar, gains.kp, gains.kd, p_ref=params.p_min)
    sim = HybridSimulator(params, law)
    sim.reset(State(params.l0 + 50.0, 0.0, max(p, params.p_min), pdot), Phase.FLIGHT)
    since = None
    while sim.t < 3.0:
        x = sim.state
        back = x.p - params.p_min <= RETURN_TOL[0] and abs(x.pdot) <= RETURN_TOL[1]
        if back and since is None:
            since = sim.t
        elif not back:
            since = None
        if since is not None and sim.t - since >= 0.05:  # back, and it stays
            return since
        sim.advance(1e-3)
    return math.inf


def evaluate(point: dict[str, float], base: HopperParams, gains: LawConfig, drop: float,
             duration: float) -> dict:
    """One sweep point: settle from the drop, then the cycle's multipliers and the return."""
    row: dict = {**point, **{m: math.nan for m in METRICS}, "status": "ok"}
    try:
        prm = base.replace(**{k: v for k, v in point.items() if k in MODEL_KEYS})
        g = gains.replace(**{k: v for k, v in point.items() if k in GAIN_KEYS})
        rows, sim = simulate_paper(prm, g, max(drop, prm.l0 + 1e-3), duration)
    except (ParameterError, ModelError) as exc:
        row["status"] = f"invalid: {exc}"
        return row
    if rows:
        last = rows[-5:]
        row["apex_above_l0"] = float(np.mean([r.apex_height for r in last])) - prm.l0
        row["stance_time"] = float(np.mean([r.stance_duration for r in last]))
        row["energy_per_hop"] = float(np.mean([r.motor_energy for r in last]))
        row["mean_stance_power"] = float(np.mean([r.mean_stance_power for r in last]))
    # settled: hopping (not a body come to rest) with the last 5 apexes within 1 mm
    row["settled"] = int(steady_state(rows) and row["apex_above_l0"] > 1e-3)
    try:
        cyc = cycle_for_paper_law(prm, g.taubar, g.kp, g.kd)
        row["max_floquet"] = float(np.max(np.abs(cyc.multipliers)))
        row["stable"] = int(cyc.stable)
    except (NoCycleError, ModelError) as exc:
        row["stable"] = 0
        row["status"] = f"no cycle: {exc}"
    lifts = [e for e in sim.events if e.kind == "liftoff"]
    if lifts:
        tr = return_time(prm, g, lifts[-1].after.p, lifts[-1].after.pdot)
        row["return_time"] = tr
        # a flight shorter than the return leaves the nut out at touchdown: 2 v/g = t_r
        row["min_hop_height"] = prm.g * tr ** 2 / 8.0
    return row


def _done_rows(path: Path, fields: list[str]) -> dict[str, dict]:
    """Complete lines of an earlier run of the same sweep (a torn last line is dropped)."""
    if not path.exists():
        with open(path, "w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=fields).writeheader()
        return {}
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames != fields:
            raise SweepError(f"{path} holds another sweep (columns {reader.fieldnames}); "
                             "use another --out")
        rows = [r for r in reader if None not in r.values() and r.get("status")]
    with open(path, "w", newline="") as fh:  # rewrite without a torn line
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return {key({k: float(r[k]) for k in fields[:fields.index("settled")]}): r for r in rows}


def run(points: list[dict[str, float]], out: Path, base: HopperParams, gains: LawConfig,
        drop: float, duration: float, workers: int | None = None,
        progress: Callable[[int, int, float], None] | None = None,
        stop_after: int | None = None, scheduler: str | None = None) -> tuple[list[dict], int]:
    """Evaluate the points not yet in ``out/sweep.csv``; returns (all rows, computed now).

    Local processes by default; ``scheduler`` is the address of a Dask distributed scheduler
    whose workers can import hopper (``tcp://host:8786``)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "sweep.csv"
    fields = list(points[0]) + list(METRICS)
    done = _done_rows(path, fields)
    todo = [p for p in points if key(p) not in done]
    if stop_after is not None:
        todo = todo[:stop_after]
    workers = workers or min(os.cpu_count() or 1, 4)
    t0, n = time.monotonic(), 0
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)

        def keep(row: dict) -> None:
            nonlocal n
            w.writerow(row)
            fh.flush()  # one complete line per point: an interrupted sweep loses nothing
            done[key({k: row[k] for k in points[0]})] = row
            n += 1
            if progress:
                progress(len(points) - len(todo) + n, len(points), time.monotonic() - t0)

        if scheduler is not None:
            from distributed import Client
            from distributed import as_completed as dask_completed

            with Client(scheduler, timeout="30s") as client:
                futures = client.map(evaluate, todo, base=base, gains=gains, drop=drop,
                                     duration=duration, pure=False)
                for f in dask_completed(futures):
                    keep(f.result())
        elif workers == 1:
            for p in todo:
                keep(evaluate(p, base, gains, drop, duration))
        else:
            with ProcessPoolExecutor(workers) as pool:
                futures = [pool.submit(evaluate, p, base, gains, drop, duration) for p in todo]
                for f in as_completed(futures):
                    keep(f.result())
    return [done[key(p)] for p in points if key(p) in done], n


def bar(done: int, total: int, elapsed: float, stream=sys.stderr) -> None:
    frac = done / total
    eta = elapsed / max(frac, 1e-9) - elapsed if done else float("nan")
    stream.write(f"\rsweep [{'#' * int(30 * frac):<30}] {done}/{total} points, "
                 f"{elapsed:.0f} s, about {eta:.0f} s left ")
    if done == total:
        stream.write("\n")
    stream.flush()


def heatmaps(rows: Iterable[dict], axes: list[tuple[str, np.ndarray]], path: Path) -> Path:
    """One panel per metric over the first two axes, the stable region outlined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (nx, xs), (ny, ys) = axes[0], axes[1]
    table = {(float(r[nx]), float(r[ny])): r for r in rows}
    panels = [("apex_above_l0", "steady apex above l0 [m]"), ("energy_per_hop", "energy/hop [J]"),
              ("mean_stance_power", "mean stance power [W]"), ("max_floquet", "max |Floquet|"),
              ("min_hop_height", "min hop height [m]"), ("stance_time", "stance time [s]")]
    fig, axs = plt.subplots(2, 3, figsize=(14, 8))
    stable = np.array([[float(table.get((x, y), {}).get("stable", "nan") or "nan") for x in xs]
                       for y in ys])
    for ax, (m, label) in zip(axs.flat, panels):
        z = np.array([[float(table.get((x, y), {}).get(m, "nan") or "nan") for x in xs]
                      for y in ys])
        im = ax.pcolormesh(xs, ys, z, shading="nearest")
        fig.colorbar(im, ax=ax)
        if np.nanmax(stable, initial=0) > 0 and len(xs) > 1 and len(ys) > 1:
            ax.contour(xs, ys, np.nan_to_num(stable), levels=[0.5], colors="w",
                       linewidths=1.5)
        ax.set_xlabel(nx), ax.set_ylabel(ny), ax.set_title(label)
    fig.suptitle("Sweep of the paper's law; white line: edge of the stable region "
                 "(largest Floquet multiplier below 1)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
