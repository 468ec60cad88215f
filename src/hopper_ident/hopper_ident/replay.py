"""Replay a recorded run through the model: the recorded torque played into the exact simulator.

A bag's ``/hopper/sensors`` sample ``k`` reports the torque the plant was given for the period
that *ends* at that sample (the simulator's held command; the hardware driver's last torque sent
to the motor), so the input over ``[t_k, t_k+1]`` is the torque reported by sample ``k + 1``. The
controller is not re-run: the replay is open loop, as in the paper's model validation (Section 6).

Pure: no ROS graph; the bag is read with :mod:`hopper_ident.analysis`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopper_control.estimator import EventKind
from hopper_ident.analysis import AnalysisError, Run, estimate, gaps, load
from hopper_sim import model
from hopper_sim.hybrid import HybridSimulator, TorqueLaw
from hopper_sim.model import ModelError, Phase, State
from hopper_sim.params import HopperParams

# A replay steps on a grid: the simulator's own period, and 100 us for a driver's jittering
# samples (each period a sum of power-of-two multiples of it). The measured positions are carried
# to the grid times with their estimated velocities (at 1 m/s, 50 us is 50 um; the correction
# leaves about 1 um).
HW_GRID = 1e-4  # s
FIT_WINDOW = 8    # samples each side for the local fit of position and velocity
HELD = TorqueLaw.held()


class ReplayError(AnalysisError):
    """The recording cannot be replayed (or fitted); the message says what it lacks."""


@dataclass
class Recording:
    """What a bag holds for a replay, as arrays over the sensor samples (SI units)."""

    source: str
    plant: str                 # simulation | hardware | unknown
    bag_params: HopperParams   # the model the recording plant reported on /hopper/plant_info
    # s since the first sample, on the grid (the replay's clock: a hardware bag's stamps are
    # wall-clock times near 1.8e9 s, where a double resolves only 2.4e-7 s, so the event
    # times and the torque's pieces of a replay on them were rounded to that)
    t: np.ndarray
    z: np.ndarray
    p: np.ndarray
    omega: np.ndarray
    u: np.ndarray              # torque over [t_k, t_k+1], length n - 1
    phase: np.ndarray          # estimated from the sensors (the project's estimator, offline)
    zdot: np.ndarray           # estimated
    apexes: np.ndarray         # sample indices of the estimated apexes
    gaps: np.ndarray           # indices k where [t_k, t_k+1] is a gap (a lost sample)
    grid: float                # s, replay step; t is on it, the periods are ``steps`` x grid
    steps: np.ndarray          # periods in grid steps, length n - 1
    # where the driver recorded when it wrote each torque: the torque as it acted, in pieces
    # between the sample times and the write times (on the grid), and each sample's piece
    pieces_t: np.ndarray | None = None     # end time of each piece
    pieces_u: np.ndarray | None = None     # torque over each piece
    sample_piece: np.ndarray | None = None  # piece ending at sample k (-1 for sample 0)
    t_origin: float = 0.0      # the first sample's stamp [s]: ``t`` + this is the bag's time
    lacks: str = ""            # what the recorder said it lost (its periods are in ``gaps``)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def stance_count(self) -> int:
        """Complete stance phases (touchdown and liftoff both seen)."""
        ph = self.phase
        td = np.flatnonzero((ph[1:] == Phase.STANCE) & (ph[:-1] == Phase.FLIGHT))
        lo = np.flatnonzero((ph[1:] == Phase.FLIGHT) & (ph[:-1] == Phase.STANCE))
        return int(sum(1 for a in td if np.any(lo > a)))


def from_bag(bag: str | Path) -> Recording:
    """Read a bag for replay; :class:`ReplayError` (or AnalysisError) says what is missing."""
    return from_run(load(bag), str(bag))


def from_run(run: Run, bag: str) -> Recording:
    """A recording from the arrays of a loaded run (``bag`` names it in messages)."""
    if len(run.t) < 3 * FIT_WINDOW:
        raise ReplayError(f"{bag}: only {len(run.t)} sensor samples")
    phase, zdot, events = estimate(run)
    # the torque the plant was given: the simulator reports its held command, the driver the
    # torque it last sent (after its own guard)
    given = run.tau if run.plant == "hardware" else run.tau_cmd
    if not np.all(np.isfinite(given)):
        raise ReplayError(f"{bag}: the sensor stream's torque has non-finite values")
    apex_t = [t for t, kind, _ in events if kind == EventKind.APEX]
    apexes = np.searchsorted(run.t, apex_t)
    dt = np.diff(run.t)
    lost = gaps(run)  # a lost sample leaves a period whose torque is unknown
    grid = HW_GRID if run.plant == "hardware" else round(float(np.median(dt)), 6)
    t = np.rint((run.t - run.t[0]) / grid) * grid
    shift = t - (run.t - run.t[0])
    steps = np.rint(np.diff(t) / grid).astype(int)
    if np.any(steps < 1):
        raise ReplayError(f"{bag}: {int(np.sum(steps < 1))} sensor samples closer than {grid} s "
                          "to the one before (duplicated stamps?)")
    rec = Recording(bag, run.plant, run.params, t, run.z + zdot * shift,
                    run.p + run.omega * run.params.r * shift, run.omega,
                    np.asarray(given[1:], dtype=float), phase, zdot, apexes, lost, grid, steps,
                    t_origin=float(run.t[0]), lacks=run.lacks())
    if run.applied is not None and len(run.applied):
        rec = with_writes(rec, run.t[0], run.applied)
    return rec


def with_writes(rec: Recording, t_first: float, applied: np.ndarray) -> Recording:
    """The recording with its torque in pieces as it acted: each written torque from its write
    time on (both put on the grid), zero before the first write."""
    if not np.all(np.isfinite(applied)):
        raise ReplayError(f"{rec.source}: the applied torque stream has non-finite values")
    k_t = np.rint((rec.t - rec.t[0]) / rec.grid).astype(np.int64)
    k_w = np.rint((applied[:, 0] - t_first) / rec.grid).astype(np.int64)
    k_w = np.clip(k_w, 0, k_t[-1])
    ends = np.unique(np.concatenate([k_t, k_w]))
    # the torque over (ends[j-1], ends[j]]: the last write at or before the piece's start
    last = np.searchsorted(k_w, ends[:-1], side="right") - 1
    u = np.where(last >= 0, applied[np.maximum(last, 0), 1], 0.0)
    return dataclasses.replace(
        rec, pieces_t=rec.t[0] + ends[1:] * rec.grid, pieces_u=u,
        sample_piece=np.searchsorted(ends, k_t) - 1)


def local_state(rec: Recording, i: int, params: HopperParams) -> State:
    """State at sample ``i`` from quadratic fits of z and p over the neighbouring samples of the
    same phase (the quantised encoders' positions are better than any one sample's difference).
    """
    n = len(rec.t)
    lo, hi = max(0, i - FIT_WINDOW), min(n, i + FIT_WINDOW + 1)
    same = np.flatnonzero(rec.phase[lo:hi] == rec.phase[i]) + lo
    tt = rec.t[same] - rec.t[i]
    cz = np.polyfit(tt, rec.z[same], 2)
    cp = np.polyfit(tt, rec.p[same], 2)
    p0 = max(float(cp[2]), params.p_min)
    return State(float(cz[2]), float(cz[1]), p0, float(cp[1]))


@dataclass
class Trace:
    """The replayed model at the recording's sample times ``t[i0..i1]``."""

    t: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    phase: np.ndarray
    tau: np.ndarray   # applied torque (after eq. 3) at each sample

    def energy(self, params: HopperParams) -> np.ndarray:
        return np.array([model.total_energy(State(*x), Phase(int(f)), params) for x, f in
                         zip(zip(self.z, self.zdot, self.p, self.pdot), self.phase)])


def replay(params: HopperParams, rec: Recording, i0: int, i1: int, x0: State,
           phase0: Phase | None = None) -> Trace:
    """Simulate from ``x0`` at sample ``i0`` to sample ``i1`` with the recorded torque, on the
    compiled engine.

    ``phase0`` defaults to the phase that ``x0`` implies (flight above ``l0``). Raises
    :class:`ModelError` when the model cannot start there (e.g. a stance state below the stop).
    """
    tr = replay_many([params], rec, [(i0, i1)], [x0], [phase0], strict=True)[0]
    assert tr is not None
    return tr


def replay_many(params: Sequence[HopperParams], rec: Recording,
                segments: Sequence[tuple[int, int]], x0: Sequence[State],
                phase0: Sequence[Phase | None] | None = None, strict: bool = False,
                plan: Plan | None = None) -> list[Trace | None]:
    """:func:`replay` of every (params[j], segments[j], x0[j]) in one batch on the compiled
    engine: each sample period is a piece with its recorded torque held, the mode selected
    anew at each, as :meth:`HybridSimulator.set_input` does. A replay the model refuses is
    None (without ``strict``; with it, the ModelError is raised). ``plan`` (of
    :func:`plan_replays` for these segments) saves building the pieces again."""
    if len(params) == 0:
        return []
    plan = plan if plan is not None else plan_replays(rec, segments)
    samples, errors = replay_samples(params, x0, plan, phase0, strict)
    out: list[Trace | None] = []
    for j, (i0, i1) in enumerate(segments):
        if errors[j] is not None:
            out.append(None)
            continue
        a = samples[j, plan.sample_index(j, i1 - i0)]
        out.append(Trace(rec.t[i0:i1 + 1], a[:, 0], a[:, 1], a[:, 2], a[:, 3],
                         a[:, 4].astype(int), a[:, 5]))
    return out


def replay_samples(params: Sequence[HopperParams], x0: Sequence[State] | np.ndarray, plan: Plan,
                   phase0: Sequence[Phase | None] | None = None, strict: bool = False
                   ) -> tuple[np.ndarray, list[str | None]]:
    """The engine's batch behind :func:`replay_many`: the state at every piece's end (z, zdot,
    p, pdot, phase, applied torque) of every replay (``plan.sample_index`` picks a segment's
    samples), and None or why the model refused each."""
    from hopper_sim.batch import sample_batch

    res = sample_batch(params, [HELD] * len(params), x0, plan.ends, plan.inputs, t0=plan.t0,
                       phases=None if phase0 is None else list(phase0), reselect=True,
                       strict=strict, ledger=False)
    assert res.samples is not None
    return res.samples, res.errors


@dataclass(frozen=True)
class Plan:
    """The engine's pieces for replays of some segments: end times and held torques (a first
    empty piece samples the start), padded to one width, the start times, and which pieces
    end at the segment's samples (None: every piece does)."""

    ends: np.ndarray
    inputs: np.ndarray
    t0: np.ndarray
    take: list[np.ndarray] | None = None

    def sample_index(self, j: int, m: int) -> np.ndarray | slice:
        """Which pieces of replay j end at its segment's m + 1 samples (the first: its start)."""
        return slice(0, m + 1) if self.take is None else self.take[j]

    def repeat(self, k: int) -> Plan:
        """The plan for the same segments k times over, in that order."""
        return Plan(np.tile(self.ends, (k, 1)), np.tile(self.inputs, (k, 1)),
                    np.tile(self.t0, k), None if self.take is None else self.take * k)


def plan_replays(rec: Recording, segments: Sequence[tuple[int, int]]) -> Plan:
    if rec.pieces_t is not None:
        return _plan_pieces(rec, segments)
    n = len(segments)
    width = max(i1 - i0 for i0, i1 in segments) + 1
    ends = np.empty((n, width))
    inputs = np.zeros((n, width))
    for j, (i0, i1) in enumerate(segments):
        m = i1 - i0
        # the ends summed period by period, as the single-run replay's clock sums them
        ends[j, :m + 1] = _clock(rec, i0, i1)
        ends[j, m + 1:] = ends[j, m]
        inputs[j, 1:m + 1] = rec.u[i0:i1]
        inputs[j, m + 1:] = rec.u[i1 - 1] if m else 0.0
    return Plan(ends, inputs, np.array([rec.t[i0] for i0, _ in segments], dtype=float))


def _plan_pieces(rec: Recording, segments: Sequence[tuple[int, int]]) -> Plan:
    """The plan from the recording's pieces of the torque as it acted."""
    assert rec.pieces_t is not None and rec.pieces_u is not None
    assert rec.sample_piece is not None
    spans = [(int(rec.sample_piece[i0]), int(rec.sample_piece[i1])) for i0, i1 in segments]
    width = max(j1 - j0 for j0, j1 in spans) + 1
    n = len(segments)
    ends = np.empty((n, width))
    inputs = np.zeros((n, width))
    take = []
    for j, ((i0, i1), (j0, j1)) in enumerate(zip(segments, spans)):
        m = j1 - j0
        ends[j, 0] = rec.t[i0]
        ends[j, 1:m + 1] = rec.pieces_t[j0 + 1:j1 + 1]
        ends[j, m + 1:] = ends[j, m]
        inputs[j, 1:m + 1] = rec.pieces_u[j0 + 1:j1 + 1]
        inputs[j, m + 1:] = inputs[j, m]
        take.append(rec.sample_piece[i0:i1 + 1] - j0)
    return Plan(ends, inputs, np.array([rec.t[i0] for i0, _ in segments], dtype=float), take)


def _clock(rec: Recording, i0: int, i1: int) -> np.ndarray:
    """The times of samples i0..i1 as :func:`replay_stepwise` reaches them: from t[i0], each
    period added in its power-of-two pieces of the grid."""
    lengths = [rec.grid * 2 ** b for b in range(12)]
    t = float(rec.t[i0])
    out = [t]
    for k in range(i0, i1):
        n = int(rec.steps[k])
        for b in range(n.bit_length() - 1, -1, -1):
            while n >= 1 << b:
                t = t + lengths[min(b, 11)]
                n -= 1 << min(b, 11)
        out.append(t)
    return np.array(out)


def replay_stepwise(params: HopperParams, rec: Recording, i0: int, i1: int, x0: State,
                    phase0: Phase | None = None) -> Trace:
    """:func:`replay` on the single-run simulator, one sample period per call from Python
    (periods of several grid steps in power-of-two pieces): the reference the batch replay is
    tested and benchmarked against."""
    if phase0 is None:
        phase0 = Phase.FLIGHT if x0.z > params.l0 else Phase.STANCE
    sim = HybridSimulator(params)
    sim.reset(x0, phase0, t=float(rec.t[i0]))
    m = i1 - i0 + 1
    out = np.empty((m, 6))
    out[0] = (*sim.state, int(sim.phase), sim.applied_torque())
    lengths = [rec.grid * 2 ** b for b in range(12)]
    for j, k in enumerate(range(i0, i1), start=1):
        sim.set_input(float(rec.u[k]))
        n = int(rec.steps[k])
        if n == 1:
            sim.advance(lengths[0])
        else:
            for b in range(n.bit_length() - 1, -1, -1):
                while n >= 1 << b:
                    sim.advance(lengths[min(b, 11)])
                    n -= 1 << min(b, 11)
        out[j] = (*sim.state, int(sim.phase), sim.applied_torque())
    return Trace(rec.t[i0:i1 + 1], out[:, 0], out[:, 1], out[:, 2], out[:, 3],
                 out[:, 4].astype(int), out[:, 5])


def hop_segments(rec: Recording) -> list[tuple[int, int]]:
    """Apex-to-apex sample ranges (from the drop's first sample if the run starts in flight),
    each holding one stance and no lost sample."""
    starts = [int(a) for a in rec.apexes]
    # a hardware run's drop is left out: the board holds the body until the motor's loop
    # first closes, so the first samples are not a free flight
    if (rec.phase[0] == Phase.FLIGHT and (not starts or starts[0] > 0)
            and rec.plant != "hardware"):
        starts.insert(0, 0)
    segs = []
    for a, b in zip(starts, starts[1:]):
        if np.any((rec.gaps >= a) & (rec.gaps < b)):
            continue
        if np.any(rec.phase[a:b + 1] == Phase.STANCE):
            segs.append((a, b))
    return segs


def require_hops(rec: Recording, need: int) -> list[tuple[int, int]]:
    """The hop segments, or a :class:`ReplayError` saying why there are too few."""
    if not np.any(rec.phase == Phase.STANCE):
        raise ReplayError(
            f"{rec.source}: no stance phases: the body never came below l0 = "
            f"{rec.bag_params.l0} m (lowest z {rec.z.min():.4f} m), so there is no hopping to "
            "fit or compare")
    segs = hop_segments(rec)
    if len(segs) < need:
        raise ReplayError(
            f"{rec.source}: only {len(segs)} complete apex-to-apex hop(s) in "
            f"{rec.duration:.2f} s of sensor data ({rec.stance_count()} stance phases, "
            f"{len(rec.gaps)} lost samples); this needs at least {need}: record a longer run")
    return segs


def input_lag(rec: Recording, params: HopperParams, segments: list[tuple[int, int]],
              lags: range = range(0, 4)) -> tuple[int, dict[int, float]]:
    """The whole-sample delay of the torque that best explains the measured body height.

    A driver sends its torque a few milliseconds after the sample it answers and stamps its
    samples when it reads them, so on hardware the torque reported at sample k may act later than
    the simulator's convention says. Returns the best lag and the z RMS error of each."""
    errs: dict[int, float] = {}
    for lag in lags:
        trial = with_lag(rec, lag)
        sq, n = 0.0, 0
        for a, b in segments:
            tr = safe_replay(params, trial, a, b, local_state(trial, a, params))
            if tr is None:
                sq, n = math.inf, 1
                break
            sq += float(np.sum((tr.z - rec.z[a:b + 1]) ** 2))
            n += b - a + 1
        errs[lag] = math.sqrt(sq / n)
    return min(errs, key=lambda k: errs[k]), errs


def torque_lag(rec: Recording, params: HopperParams, segments: list[tuple[int, int]]
               ) -> tuple[int, dict[int, float]]:
    """The lag to replay with: none for the simulator (its convention is exact by construction;
    a search at wrong parameters would only trade their error for a false lag), the best of
    :func:`input_lag` at the given parameters for anything else."""
    if rec.plant == "simulation" or rec.pieces_t is not None:
        return 0, {}  # the writes' own times say when each torque acted
    return input_lag(rec, params, segments)


def with_lag(rec: Recording, lag: int) -> Recording:
    """The recording with its torque acting ``lag`` samples later."""
    if lag == 0:
        return rec
    return dataclasses.replace(rec, u=np.concatenate([np.full(lag, rec.u[0]),
                                                      rec.u[:len(rec.u) - lag]]))


def safe_replay(params: HopperParams, rec: Recording, i0: int, i1: int, x0: State
                ) -> Trace | None:
    """:func:`replay`, or None where the model refuses the start state."""
    try:
        return replay(params, rec, i0, i1, x0)
    except ModelError:
        return None
