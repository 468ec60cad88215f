"""Sweeps of the paper's law over model and controller parameters, with the stability of each
point's hopping cycle.

The points are computed in chunks on the compiled batch engine (:func:`evaluate_batch`), each
chunk's rows written to the CSV as complete lines when it finishes; a sweep started again over
the same folder computes only the points that are not there yet. :func:`evaluate` is the same
point on the single-run simulator, step by step: the reference the batch is tested against.
"""

from __future__ import annotations

import csv
import itertools
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hopper_sim._engine import EV_APEX, EV_LO, EV_TD
from hopper_sim.batch import ModeCache, sample_batch, simulate_batch, use_cores
from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.law_config import LawConfig
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import MODEL_KEYS, HopperParams, ParameterError
from hopper_sim.simulate import simulate_paper, steady_state
from hopper_sim.stability import NoCycleError, cycle_for_paper_law, cycles_for_paper_law

GAIN_KEYS = ("taubar", "kp", "kd")
METRICS = ("settled", "apex_above_l0", "stance_time", "energy_per_hop", "mean_stance_power",
           "max_floquet", "stable", "return_time", "min_hop_height", "status")
RETURN_TOL = (0.5e-3, 5e-3)  # m, m/s: the nut is back at its stop within these
PANELS = {"apex_above_l0": "steady apex above l0 [m]", "energy_per_hop": "energy/hop [J]",
          "mean_stance_power": "mean stance power [W]", "max_floquet": "max |Floquet|",
          "min_hop_height": "min hop height [m]", "stance_time": "stance time [s]"}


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


class Grid(Sequence):
    """The points of a sweep, every combination of the axes' values, made on demand (a
    million-point grid is a few arrays, not a million dicts)."""

    def __init__(self, axes: list[tuple[str, np.ndarray]]) -> None:
        self.names = [a[0] for a in axes]
        if len(set(self.names)) != len(self.names):
            raise SweepError(f"--grid: each parameter once (got {', '.join(self.names)})")
        self.values = [np.asarray(a[1], dtype=float) for a in axes]
        self.shape = tuple(len(v) for v in self.values)

    def __len__(self) -> int:
        return int(np.prod(self.shape))

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        if not -len(self) <= i < len(self):
            raise IndexError(f"point {i} of a {len(self)}-point grid")
        idx = np.unravel_index(i % len(self), self.shape)
        return {n: float(v[k]) for n, v, k in zip(self.names, self.values, idx)}

    def index_of(self, point: dict[str, float]) -> int | None:
        """The point's index, or None when it is not on this grid."""
        idx = []
        for n, v in zip(self.names, self.values):
            hit = np.flatnonzero(v == point[n])
            if not len(hit):
                return None
            idx.append(int(hit[0]))
        return int(np.ravel_multi_index(idx, self.shape))


def grid(axes: list[tuple[str, np.ndarray]]) -> Grid:
    return Grid(axes)


def point_setup(point: dict[str, float], base: HopperParams,
                gains: LawConfig) -> tuple[HopperParams, LawConfig]:
    """The robot and the gains of a sweep point (ParameterError names a bad value)."""
    prm = base.replace(**{k: v for k, v in point.items() if k in MODEL_KEYS})
    return prm, gains.replace(**{k: v for k, v in point.items() if k in GAIN_KEYS})


def paper_law(params: HopperParams, gains: LawConfig) -> TorqueLaw:
    """The paper's law with these gains, the flight PD returning the nut to its stop."""
    return TorqueLaw.paper(params, gains.taubar, gains.kp, gains.kd, p_ref=params.p_min)


def return_time(params: HopperParams, gains: LawConfig, p: float, pdot: float) -> float:
    """Time [s] the flight PD needs to bring the nut from its liftoff state back to its stop."""
    law = paper_law(params, gains)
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
        prm, g = point_setup(point, base, gains)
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


# -- the same points in batches, on the compiled engine ----------------------------------------

TICK = 1e-3      # s, the return-time search's sample step
HOLD = 0.05      # s, how long the nut must stay back
T_MAX = 3.0      # s, the search's limit
FIRST_LOOK = 1.0  # s, the coarse samples' first stretch (the nut is back well before it)


def _ticks() -> np.ndarray:
    """The search's sample times, summed as the single search sums them."""
    t, out = 0.0, [0.0]
    while t < T_MAX:
        t += TICK
        out.append(t)
    return np.array(out)


TICKS = _ticks()


def return_times(params: list[HopperParams], gains: list[LawConfig], p: np.ndarray,
                 pdot: np.ndarray, coarse: int = 10, window: int = 100,
                 modes: ModeCache | None = None) -> np.ndarray:
    """:func:`return_time` for every set, in batches: the state every ``coarse`` ticks
    first. A stretch back at the stop that lasts ``HOLD`` spans at least ``HOLD / TICK`` ticks,
    so it holds at least ``HOLD / TICK // coarse`` coarse samples in a row: only around such
    runs is the state sampled at every tick, from the coarse sample before the run (not back)
    to the one after it, ``window`` ticks at a time. The coarse samples go up to
    ``FIRST_LOOK`` first; only the sets whose nut is not back by then go on to ``T_MAX``."""
    n = len(params)
    laws = [paper_law(prm, g) for prm, g in zip(params, gains)]
    last = int(np.searchsorted(TICKS, T_MAX))  # ticks sampled while t < T_MAX: 0 .. last - 1
    marks = np.arange(0, last, coarse)
    split = min(int(np.searchsorted(marks, round(FIRST_LOOK / TICK))), len(marks))
    xs = np.zeros((n, len(marks), 4))
    xs[:, 0] = [(prm.l0 + 50.0, 0.0, max(pi, prm.p_min), vi)
                for prm, pi, vi in zip(params, p, pdot)]
    p_min = np.array([prm.p_min for prm in params])
    need = int(round(HOLD / TICK)) // coarse  # coarse samples at least in such a stretch
    out = np.full(n, math.inf)
    pending = list(range(n))
    checked = 0  # runs ending before this coarse sample were searched in an earlier stretch
    for lo_m, hi_m in ((1, split), (split, len(marks))):
        if not pending or hi_m <= lo_m:
            continue
        res = sample_batch([params[i] for i in pending], [laws[i] for i in pending],
                           [State(*xs[i, lo_m - 1]) for i in pending],
                           np.tile(TICKS[marks[lo_m:hi_m]], (len(pending), 1)),
                           t0=np.full(len(pending), TICKS[marks[lo_m - 1]]),
                           phases=[Phase.FLIGHT] * len(pending), modes=modes, ledger=False)
        assert res.samples is not None
        xs[pending, lo_m:hi_m] = res.samples[:, :, :4]
        back = ((xs[pending, :hi_m, 2] - p_min[pending, None] <= RETURN_TOL[0])
                & (np.abs(xs[pending, :hi_m, 3]) <= RETURN_TOL[1]))
        # candidate windows (first tick, last tick, the state at the first) around each long
        # enough coarse run, sampled at every tick up to ``window`` ticks at a time; a run
        # still open at this stretch's last sample is searched up to that sample, and from
        # its start again in the next stretch if no return was found in it
        known = len(marks) if hi_m == len(marks) else hi_m - 1
        todo = {i: [(marks[a - 1] if a else 0,
                     marks[e] if e == known else marks[e + 1] if e + 1 < len(marks) else last - 1,
                     xs[i, a - 1 if a else 0]) for a, e in _runs(back[j])
                    if e - a + 1 >= need and e >= checked]
                for j, i in enumerate(pending)}
        _search_windows(params, laws, todo, p_min, window, modes, out)
        checked = known
        pending = [i for i in pending if not math.isfinite(out[i])]
    return out


def _search_windows(params: list[HopperParams], laws: list[TorqueLaw],
                    todo: dict[int, list], p_min: np.ndarray, window: int,
                    modes: ModeCache | None, out: np.ndarray) -> None:
    """Sample each set's candidate windows at every tick, in order, in batches, until one
    holds a return (into ``out``)."""
    while any(todo.values()):
        sets = [i for i, w in todo.items() if w]
        wins = [(lo, min(hi, lo + window), x) for lo, hi, x in (todo[i][0] for i in sets)]
        los = np.array([lo for lo, _, _ in wins], dtype=np.int64)
        his = np.array([hi for _, hi, _ in wins], dtype=np.int64)
        width = int(np.max(his - los))
        ends = TICKS[np.minimum(los[:, None] + np.arange(1, width + 1), his[:, None])]
        fine = sample_batch([params[i] for i in sets], [laws[i] for i in sets],
                            [State(*x) for _, _, x in wins], ends, t0=TICKS[los],
                            phases=[Phase.FLIGHT] * len(sets), modes=modes, ledger=False)
        assert fine.samples is not None
        for j, (i, (lo, hi, x)) in enumerate(zip(sets, wins)):
            ys = np.vstack([x[None, :], fine.samples[j, :hi - lo, :4]])
            found, open_at = _first_return(ys, p_min[i], lo)
            run_hi = todo[i][0][1]
            if found is not None:
                out[i] = found
                todo[i] = []
            elif hi < run_hi:  # go on from the open stretch's start, or from the window's end
                k = hi if open_at is None else open_at
                todo[i][0] = (k, run_hi, ys[k - lo])
            else:
                todo[i] = todo[i][1:]


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) index of every run of True."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1))


def _first_return(xs: np.ndarray, p_min: float, first_tick: int = 0
                  ) -> tuple[float | None, int | None]:
    """The start of the first stretch of samples (ticks ``first_tick``, ``first_tick + 1``,
    ...) back at the stop that lasts ``HOLD``; else None and the tick where a stretch still
    open at the last sample began (None if the last sample is not back)."""
    back = (xs[:, 2] - p_min <= RETURN_TOL[0]) & (np.abs(xs[:, 3]) <= RETURN_TOL[1])
    runs = _runs(back)
    for a, e in runs:
        if TICKS[first_tick + e] - TICKS[first_tick + a] >= HOLD:
            return float(TICKS[first_tick + a]), None
    return None, (first_tick + int(runs[-1][0]) if runs and back[-1] else None)


def _hops(ev: np.ndarray) -> np.ndarray:
    """(apex height, stance time, stance motor work) of each complete hop of a settling run's
    events, as :class:`hopper_sim.simulate.HopTracker` tabulates them: from a touchdown to the
    next, the hop's last liftoff and its last apex after its first liftoff."""
    kinds = ev[:, 1]
    td = np.flatnonzero(kinds == EV_TD)
    lo = np.flatnonzero(kinds == EV_LO)
    ap = np.flatnonzero(kinds == EV_APEX)
    if len(td) < 2 or not len(lo) or not len(ap):
        return np.empty((0, 3))
    start, end = td[:-1], td[1:]
    first_lo = np.searchsorted(lo, start, side="right")   # into lo: the first after start
    last_lo = np.searchsorted(lo, end, side="left") - 1    # the last before end
    last_ap = np.searchsorted(ap, end, side="left") - 1    # into ap: the last before end
    lifted = first_lo <= last_lo
    fl = lo[np.minimum(first_lo, len(lo) - 1)]
    done = lifted & (last_ap >= 0) & (ap[np.maximum(last_ap, 0)] > fl)
    s, li, ai = start[done], lo[last_lo[done]], ap[last_ap[done]]
    return np.column_stack([ev[ai, 2], ev[li, 0] - ev[s, 0], ev[li, 6] - ev[s, 6]])


def evaluate_batch(points: list[dict[str, float]], base: HopperParams, gains: LawConfig,
                   drop: float, duration: float) -> list[dict]:
    """:func:`evaluate` for many points at once: each stage (the settling runs, the cycle's
    settling runs, every Newton round with its finite differences, the nut's return) is one
    batch on the compiled engine, over the machine's cores."""
    rows: list[dict] = [{**pt, **{m: math.nan for m in METRICS}, "status": "ok"}
                        for pt in points]
    ok, prms, gs = [], [], []
    for i, pt in enumerate(points):
        try:
            prm, g = point_setup(pt, base, gains)
            g.check(prm)
        except (ParameterError, ModelError) as exc:
            rows[i]["status"] = f"invalid: {exc}"
            continue
        ok.append(i)
        prms.append(prm)
        gs.append(g)
    if not ok:
        return rows
    laws = [paper_law(prm, g) for prm, g in zip(prms, gs)]
    drops = [State(max(drop, prm.l0 + 1e-3), 0.0, prm.p_min, 0.0) for prm in prms]
    modes = ModeCache()  # every stage runs the same robots and laws: modes built once
    try:
        return _evaluate_stages(rows, ok, prms, gs, laws, drops, duration, modes)
    finally:
        modes.release()


def _evaluate_stages(rows: list[dict], ok: list[int], prms: list[HopperParams],
                     gs: list[LawConfig], laws: list[TorqueLaw], drops: list[State],
                     duration: float, modes: ModeCache) -> list[dict]:
    settle = simulate_batch(prms, laws, drops, duration, strict=False, modes=modes)
    lift = np.full((len(ok), 2), np.nan)
    guess = np.full((len(ok), 3), np.nan)
    for j, i in enumerate(ok):
        row = rows[i]
        if settle.errors[j] is not None:
            row["status"] = f"invalid: {settle.errors[j]}"
            continue
        ev = settle.events[j]
        hops = _hops(ev)
        if len(hops):
            last = hops[-5:]
            row["apex_above_l0"] = float(np.mean(last[:, 0])) - prms[j].l0
            row["stance_time"] = float(np.mean(last[:, 1]))
            row["energy_per_hop"] = float(np.mean(last[:, 2]))
            row["mean_stance_power"] = float(np.mean(last[:, 2] / last[:, 1]))
        steady = len(hops) >= 5 and np.ptp(hops[-5:, 0]) <= 1e-3
        row["settled"] = int(steady and row["apex_above_l0"] > 1e-3)
        td = ev[ev[:, 1] == EV_TD]
        if row["settled"]:  # Newton starts from the settled hopping
            guess[j] = td[-1, 7:11][[1, 2, 3]]
        lo = ev[ev[:, 1] == EV_LO]
        if len(lo):
            lift[j] = lo[-1, 4:6]  # p, pdot after the last liftoff
    run_ok = [j for j, i in enumerate(ok) if settle.errors[j] is None]
    cycles = cycles_for_paper_law([prms[j] for j in run_ok],
                                  [(gs[j].taubar, gs[j].kp, gs[j].kd) for j in run_ok],
                                  guesses=guess[run_ok], modes=modes)
    for j, cyc in zip(run_ok, cycles):
        row = rows[ok[j]]
        if isinstance(cyc, NoCycleError):
            row["stable"] = 0
            row["status"] = f"no cycle: {cyc}"
        else:
            row["max_floquet"] = float(np.max(np.abs(cyc.multipliers)))
            row["stable"] = int(cyc.stable)
    lifted = [j for j in run_ok if np.isfinite(lift[j, 0])]
    if lifted:
        trs = return_times([prms[j] for j in lifted], [gs[j] for j in lifted],
                           lift[lifted, 0], lift[lifted, 1], modes=modes)
        for j, tr in zip(lifted, trs):
            rows[ok[j]]["return_time"] = float(tr)
            rows[ok[j]]["min_hop_height"] = float(prms[j].g * tr ** 2 / 8.0)
    return rows


CHUNK = 64  # points per batch (and per Dask task)


@dataclass
class Summary:
    """What a sweep found, gathered row by row as they are written (memory does not grow with
    the number of points): counts, the fastest settling stable point and, for the heat maps,
    the last row of every cell of the first two axes."""

    names: list[str]
    total: int
    computed: int = 0
    rows: int = 0
    stable: int = 0
    settled: int = 0
    best: dict | None = None
    cells: dict = field(default_factory=dict)

    def add(self, row: dict) -> None:
        self.rows += 1
        stable = _number(row["stable"]) == 1
        self.stable += stable
        self.settled += _number(row["settled"]) == 1
        if stable and (self.best is None
                       or _number(row["max_floquet"]) < _number(self.best["max_floquet"])):
            self.best = dict(row)
        if len(self.names) >= 2:
            self.cells[(_number(row[self.names[0]]), _number(row[self.names[1]]))] = {
                k: row[k] for k in (*self.names[:2], "stable", *PANELS)}


def _number(v) -> float:
    return float(v) if v not in ("", None) else math.nan


def read_rows(path: Path) -> Iterator[dict]:
    """The complete rows of a sweep's CSV, one at a time."""
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            if None not in r.values() and r.get("status"):
                yield r


def _resume(path: Path, fields: list[str], points: Grid, summary: Summary) -> np.ndarray:
    """Which points an earlier run of the same sweep finished (a torn last line is dropped
    from the file); their rows go into the summary."""
    done = np.zeros(len(points), dtype=bool)
    if not path.exists():
        with open(path, "w", newline="") as fh:
            csv.DictWriter(fh, fieldnames=fields).writeheader()
        return done
    with open(path, newline="") as fh:
        head = csv.DictReader(fh).fieldnames
    if head != fields:
        raise SweepError(f"{path} holds another sweep (columns {head}); use another --out")
    tmp = path.with_suffix(".csv.part")
    with open(tmp, "w", newline="") as fh:  # rewritten without a torn line, row by row
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        for r in read_rows(path):
            w.writerow(r)
            i = points.index_of({n: float(r[n]) for n in points.names})
            if i is not None and not done[i]:
                done[i] = True
                summary.add(r)
    os.replace(tmp, path)
    return done


def _chunks(todo: Iterable[int], size: int) -> Iterator[list[int]]:
    it = iter(todo)
    while batch := list(itertools.islice(it, size)):
        yield batch


def run(points: Grid, out: Path, base: HopperParams, gains: LawConfig, drop: float,
        duration: float, workers: int | None = None,
        progress: Callable[[int, int, int, float], None] | None = None,
        stop_after: int | None = None, scheduler: str | None = None,
        chunk: int = CHUNK) -> Summary:
    """Evaluate the points not yet in ``out/sweep.csv``, ``chunk`` at a time on the batch
    engine, each chunk's rows written as it finishes.

    Locally the engine's threads use ``workers`` cores (default: all); ``scheduler`` is the
    address of a Dask distributed scheduler whose workers can import hopper
    (``tcp://host:8786``): each of its tasks is one chunk. ``progress(done, total, computed
    now, elapsed s)`` is called after each chunk."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "sweep.csv"
    fields = list(points.names) + list(METRICS)
    summary = Summary(points.names, len(points))
    done = _resume(path, fields, points, summary)
    todo: Iterable[int] = (i for i in range(len(points)) if not done[i])
    if stop_after is not None:
        todo = itertools.islice(todo, stop_after)
    t0 = time.monotonic()
    with open(path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)

        def keep(rows: list[dict]) -> None:
            w.writerows(rows)
            fh.flush()  # complete lines only: an interrupted sweep loses no finished chunk
            for row in rows:
                summary.add(row)
            summary.computed += len(rows)
            if progress:
                progress(summary.rows, len(points), summary.computed, time.monotonic() - t0)

        jobs = ([points[i] for i in idx] for idx in _chunks(todo, chunk))
        if scheduler is not None:
            _on_dask(scheduler, jobs, keep, base, gains, drop, duration)
        else:
            use_cores(workers)
            for job in jobs:
                keep(evaluate_batch(job, base, gains, drop, duration))
    return summary


def _on_dask(scheduler: str, jobs: Iterator[list[dict]], keep: Callable[[list[dict]], None],
             base: HopperParams, gains: LawConfig, drop: float, duration: float) -> None:
    """Chunks as Dask tasks, a few per worker in flight (the points are made as they go)."""
    from distributed import Client
    from distributed import as_completed as dask_completed

    with Client(scheduler, timeout="30s") as client:
        ahead = 2 * max(1, len(client.scheduler_info().get("workers", {})))
        submit = lambda job: client.submit(evaluate_batch, job, base, gains, drop,  # noqa: E731
                                           duration, pure=False)
        pending = dask_completed([submit(j) for j in itertools.islice(jobs, ahead)])
        for f in pending:
            keep(f.result())
            nxt = next(jobs, None)
            if nxt is not None:
                pending.add(submit(nxt))


def bar(done: int, total: int, computed: int, elapsed: float, stream=sys.stderr) -> None:
    """Progress: points done of all, points per second computed now, and the time left."""
    rate = computed / elapsed if elapsed > 0 else math.nan
    left = (total - done) / rate if rate > 0 else math.nan
    stream.write(f"\rsweep [{'#' * int(30 * done / max(total, 1)):<30}] {done}/{total} points, "
                 f"{rate:.0f} points/s, {elapsed:.0f} s, about {left:.0f} s left ")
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
    panels = list(PANELS.items())
    fig, axs = plt.subplots(2, 3, figsize=(14, 8))
    stable = np.array([[float(table.get((x, y), {}).get("stable", "nan") or "nan") for x in xs]
                       for y in ys])
    for ax, (m, label) in zip(axs.flat, panels):
        z = np.array([[float(table.get((x, y), {}).get(m, "nan") or "nan") for x in xs]
                      for y in ys])
        ax.set_facecolor("0.75")  # grey where a point has no value (NaN: no cycle, say)
        im = ax.pcolormesh(xs, ys, z, shading="nearest")
        fig.colorbar(im, ax=ax)
        if np.nanmax(stable, initial=0) > 0 and len(xs) > 1 and len(ys) > 1:
            ax.contour(xs, ys, np.nan_to_num(stable), levels=[0.5], colors="w",
                       linewidths=1.5)
        ax.set_xlabel(nx), ax.set_ylabel(ny), ax.set_title(label)
    fig.suptitle("Sweep of the paper's law; white line: edge of the stable region "
                 "(largest Floquet multiplier below 1); grey: no value")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
