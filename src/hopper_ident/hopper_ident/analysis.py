"""Analyse a recorded hopping run from the bag alone (no ROS graph): per-hop table recomputed from
the sensor stream, its comparison with the controller's own summaries, and the paper's figures.

The hop table uses only what the real leg measures (``/hopper/sensors``); phases come from the
project's estimator run offline over that stream, so a bag from the hardware driver is analysed
the same way. Where the bag also holds ``/hopper/sim/truth`` (simulator runs), the same table is
computed from the truth, for comparison.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hopper_bag.losses import TopicLosses, in_bag
from hopper_bag.repair import find_mcap
from hopper_control.estimator import EventKind, PhaseEstimator
from hopper_sim import model
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams

# A lost sample (a gap) leaves a longer period. The simulator's period is exact, so 1.5 periods is
# a gap there; a driver's period jitters, and it holds its last torque for up to its host command
# timeout (20 ms by default), so only longer periods are gaps there.
SIM_GAP = 1.5
HW_GAP = 0.02  # s
# the recorder's own account of what it did not get (hopper_bag.losses) marks the periods of
# these streams' losses as gaps too: a lost sample, or a lost torque write (hardware), leaves a
# period whose torque the replay cannot know
ACCOUNTED = ("/hopper/sensors", "/hopper/applied_torque")


class AnalysisError(ValueError):
    """The bag lacks what the analysis needs; the message says what."""


@dataclass
class Hop:
    hop: int
    t_touchdown: float          # s (sample time)
    touchdown_velocity: float   # m/s
    liftoff_velocity: float     # m/s
    stance_duration: float      # s
    flight_duration: float      # s
    apex_height: float          # m, z at the apex
    motor_energy: float         # J, integral of torque x motor speed over stance
    mean_stance_power: float    # W
    peak_power: float           # W
    peak_torque: float          # Nm
    gaps: int = 0               # periods of the hop that lack samples (lost in the bag)


@dataclass
class Run:
    """The recorded streams as arrays (SI units), indexed by sample."""

    t: np.ndarray
    z: np.ndarray
    p: np.ndarray
    omega: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    truth: dict[str, np.ndarray] | None
    summaries: list[dict]
    params: HopperParams
    plant: str
    applied: np.ndarray | None = None  # (n, 2) time and torque of every write (hardware)
    lost: dict[str, TopicLosses] | None = None  # what the recorder said it did not get

    def lacks(self) -> str:
        """What the recorder said it lost, in words (empty: nothing)."""
        if not self.lost:
            return ""
        return ("its recorder lost " + ", ".join(f"{t.lost} messages of {name}"
                                                 for name, t in self.lost.items())
                + " (it fell behind)")


def load(bag: str | Path) -> Run:
    from mcap_ros2.reader import read_ros2_messages

    path = find_mcap(Path(bag))
    sensors, truth, summaries, info, applied = [], [], [], None, []
    for m in read_ros2_messages(str(path)):
        topic, msg = m.channel.topic, m.ros_msg
        if topic == "/hopper/sensors":
            s = msg.header.stamp
            sensors.append((s.sec + s.nanosec * 1e-9, msg.body_height, msg.actuator_length,
                            msg.motor_velocity, msg.motor_torque, msg.commanded_torque))
        elif topic == "/hopper/sim/truth":
            s = msg.header.stamp
            truth.append((s.sec + s.nanosec * 1e-9, msg.phase, msg.body_height,
                          msg.body_velocity, msg.actuator_length, msg.actuator_velocity))
        elif topic == "/hopper/hop_summary":
            summaries.append({k: getattr(msg, k) for k in (
                "hop", "apex_height", "touchdown_velocity", "liftoff_velocity", "stance_duration",
                "flight_duration", "motor_energy", "mean_stance_power", "peak_power",
                "peak_torque")})
        elif topic == "/hopper/plant_info":
            info = msg
        elif topic == "/hopper/applied_torque":
            s = msg.header.stamp
            applied.append((s.sec + s.nanosec * 1e-9, msg.torque))
    if not sensors:
        raise AnalysisError(f"{bag}: no /hopper/sensors messages: nothing to analyse")
    sensors.sort()
    a = np.array(sensors)
    if a[-1, 0] - a[0, 0] < 0.5:
        raise AnalysisError(f"{bag}: only {a[-1, 0] - a[0, 0]:.3f} s of sensor data (need 0.5 s)")
    params = HopperParams()
    if info is not None:
        known = {f for f in params.as_dict()}
        params = HopperParams.from_mapping({k: v for k, v in zip(info.parameter_names,
                                                                  info.parameter_values)
                                            if k in known})
    tr = None
    if truth:
        truth.sort()
        b = np.array(truth)
        tr = {"t": b[:, 0], "phase": b[:, 1], "z": b[:, 2], "zdot": b[:, 3], "p": b[:, 4],
              "pdot": b[:, 5]}
    return Run(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5], tr, summaries, params,
               info.plant if info is not None else "unknown",
               np.array(sorted(applied)).reshape(-1, 2) if applied else None, _losses(path))


def _losses(path: Path) -> dict[str, TopicLosses]:
    """The recorder's account of lost messages in the bag (hopper_bag.losses)."""
    try:
        return in_bag(path)
    except ValueError as exc:
        raise AnalysisError(f"{path}: {exc}") from exc


def gaps(run: Run) -> np.ndarray:
    """Indices k where the period [t_k, t_k+1] lost samples (see SIM_GAP, HW_GAP), lies
    within a span of the recorder's account of lost messages (ACCOUNTED), or starts more than
    HW_GAP after a hardware bag's last torque write."""
    dt = np.diff(run.t)
    limit = SIM_GAP * float(np.median(dt)) if run.plant == "simulation" else HW_GAP
    found = np.flatnonzero(dt > limit)
    if run.applied is not None and len(run.applied):
        # past the last torque write recorded the torque is not known: a recorder that stopped
        # short of the stream (hopper_bag.audit), or a driver that no longer wrote
        found = np.union1d(found, np.flatnonzero(run.t[:-1] > run.applied[-1, 0] + HW_GAP))
    spans = [s for name in ACCOUNTED for s in (run.lost or {}).get(name, TopicLosses()).spans]
    if not spans:
        return found
    ns = np.array(spans, dtype=np.int64)[:, :2]
    ends = ns // 1_000_000_000 + (ns % 1_000_000_000) * 1e-9  # as the stamps were read
    # what was lost lies strictly between the recorded messages before and after it: the
    # periods [t_k, t_k+1] that overlap that open interval
    first = np.maximum(np.searchsorted(run.t, ends[:, 0], side="right") - 1, 0)
    last = np.minimum(np.searchsorted(run.t, ends[:, 1], side="left") - 1, len(run.t) - 2)
    marked = [np.arange(a, b + 1) for a, b in zip(first, last) if b >= a]
    return np.union1d(found, np.concatenate(marked)).astype(int) if marked else found


def estimate(run: Run) -> tuple[np.ndarray, np.ndarray, list[tuple[float, EventKind, float]]]:
    """Phase and body velocity from the sensors (the estimator, offline), and its events."""
    est = PhaseEstimator(run.params)
    phase = np.empty(len(run.t), dtype=int)
    zdot = np.empty(len(run.t))
    events = []
    for i, (t, z, p, tau) in enumerate(zip(run.t, run.z, run.p, run.tau)):
        e, evs = est.update(float(t), float(z), float(p), float(tau))
        phase[i], zdot[i] = int(e.phase), e.zdot
        events += [(float(t), kind, ee.zdot if kind != EventKind.APEX else ee.z)
                   for kind, ee in evs]
    return phase, zdot, events


def hop_table(t: np.ndarray, phase: np.ndarray, z: np.ndarray, zdot: np.ndarray,
              power: np.ndarray, tau: np.ndarray, settle: int = 0, g: float = 9.81,
              lost: np.ndarray | None = None) -> list[Hop]:
    """Hops (touchdown to touchdown) from per-sample phase, height, velocity, power, torque.

    ``settle`` samples after liftoff the velocity is taken and carried back ballistically: a
    filtered estimate needs a few samples to follow the momentum step of liftoff. ``lost``
    (from :func:`gaps`) counts each hop's periods that lack samples."""
    td = np.flatnonzero((phase[1:] == Phase.STANCE) & (phase[:-1] == Phase.FLIGHT)) + 1
    lo = np.flatnonzero((phase[1:] == Phase.FLIGHT) & (phase[:-1] == Phase.STANCE)) + 1
    hops = []
    for n, (a, b) in enumerate(zip(td, td[1:]), start=1):
        l_idx = lo[(lo > a) & (lo < b)]
        if len(l_idx) != 1:
            continue
        l = int(l_idx[0])
        dt = np.diff(t[a:l + 1])
        energy = float(np.sum(power[a:l] * dt))
        stance = float(t[l] - t[a])
        k = min(l + settle, b - 1)
        v_lo = float(zdot[k] + g * (t[k] - t[l]))
        hops.append(Hop(n, float(t[a]), float(zdot[a]), v_lo, stance,
                        float(t[b] - t[l]), float(np.max(z[l:b])), energy, energy / stance,
                        float(np.max(power[a:l])), float(np.max(np.abs(tau[a:l]))),
                        0 if lost is None else int(np.sum((lost >= a) & (lost < b)))))
    return hops


def analyse(bag: str | Path, out: str | Path) -> dict:
    """Write the table (CSV), the figures (PNG) and index.html into ``out``; returns a summary."""
    run = load(bag)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    phase, zdot, events = estimate(run)
    power = run.tau * run.omega
    # the estimator follows liftoff's momentum step within about 15 ms; carry its velocity back
    # over that time with gravity and the planarizer friction (the flight deceleration)
    decel = run.params.g + run.params.F_z / run.params.m_bnt
    lost = gaps(run)
    hops = hop_table(run.t, phase, run.z, zdot, power, run.tau, settle=15, g=decel, lost=lost)
    if len(hops) < 2:
        raise AnalysisError(f"{bag}: fewer than two complete hops in the sensor stream")
    _write_csv(out / "hops.csv", hops)
    result: dict[str, Any] = {
        "hops": hops, "truth_hops": None, "comparison": _compare(hops, run.summaries),
        "l0": run.params.l0, "gaps": [(float(run.t[k]), float(run.t[k + 1])) for k in lost],
        "lacks": run.lacks()}
    if run.truth is not None:
        tr = run.truth
        # truth samples carry the same stamps as the sensors: power from the recorded torque
        tau_t = np.interp(tr["t"], run.t, run.tau)
        omega_t = tr["pdot"] / run.params.r
        result["truth_hops"] = hop_table(tr["t"], tr["phase"].astype(int), tr["z"], tr["zdot"],
                                         tau_t * omega_t, tau_t)
        _write_csv(out / "hops_truth.csv", result["truth_hops"])
    figures = _figures(run, phase, zdot, power, hops, out)
    _index(out, run, hops, result["comparison"], figures)
    result["figures"] = figures
    return result


def _write_csv(path: Path, hops: list[Hop]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(asdict(hops[0])))
        w.writeheader()
        for h in hops:
            w.writerow(asdict(h))


def _compare(hops: list[Hop], summaries: list[dict]) -> list[dict]:
    """Recomputed hops against the controller's HopSummary, matched by touchdown velocity."""
    rows = []
    for s in summaries:
        best = min(hops, key=lambda h: abs(h.touchdown_velocity - s["touchdown_velocity"])
                   + abs(h.stance_duration - s["stance_duration"]), default=None)
        if best is None:
            continue
        rows.append({"hop": s["hop"], "apex_diff": best.apex_height - s["apex_height"],
                     "stance_diff": best.stance_duration - s["stance_duration"],
                     "energy_diff": best.motor_energy - s["motor_energy"]})
    return rows


def _figures(run: Run, phase, zdot, power, hops, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    prm, t = run.params, run.t
    names = []

    def shade(ax):
        st = phase == Phase.STANCE
        ax.fill_between(t, 0, 1, where=st, transform=ax.get_xaxis_transform(), color="0.9",
                        label="stance (estimated)")

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)

    fig, ax = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    shade(ax[0]), shade(ax[1])
    ax[0].plot(t, run.z, lw=0.8, label="body height z")
    ax[0].axhline(prm.l0, color="k", lw=0.6, ls="--", label="l0")
    ax[0].set_ylabel("z [m]")
    ax[1].plot(t, run.p * 1e3, lw=0.8, color="C1", label="actuator length p")
    ax[1].set_ylabel("p [mm]")
    ax[1].set_xlabel("time [s]")
    ax[0].legend(loc="upper right", fontsize=8), ax[1].legend(loc="upper right", fontsize=8)
    ax[0].set_title("Body height and actuator length (after the paper's Fig. 5)")
    save(fig, "height_actuator.png")

    x = [State(z, zd, p, om * prm.r) for z, zd, p, om in zip(run.z, zdot, run.p, run.omega)]
    ph = [Phase(int(v)) for v in phase]
    kin = np.array([model.kinetic_energy(s, f, prm) for s, f in zip(x, ph)])
    grav = np.array([model.gravitational_energy(s, f, prm) for s, f in zip(x, ph)])
    spring = np.array([model.spring_energy(s, f, prm) for s, f in zip(x, ph)])
    grav0 = grav - prm.m_bnt * prm.g * prm.l0
    def series(name, title, ylabel, curves):
        """A time plot with stance shaded; curves are (values, label or None, style kwargs)."""
        fig, ax = plt.subplots(figsize=(9, 4))
        shade(ax)
        for values, label, style in curves:
            ax.plot(t, values, label=label, **{"lw": 0.8, **style})
        ax.set_xlabel("time [s]"), ax.set_ylabel(ylabel)
        ax.set_title(title)
        if any(label for _, label, _ in curves):
            ax.legend(loc="upper right", fontsize=8)
        save(fig, name)

    series("energy.png", "Energy and its parts, from the measured state (after Figs. 6-7)",
           "energy [J]", [(kin, "kinetic", {}), (grav0, "gravitational (from z = l0)", {}),
                          (spring, "spring", {}),
                          (kin + grav0 + spring, "total", {"lw": 1.2, "color": "k"})])
    series("torque.png", "Commanded and applied torque (after Fig. 8)", "motor torque [Nm]",
           [(run.tau_cmd, "commanded", {}), (run.tau, "applied (after eq. 3)", {"ls": "--"})])
    series("power.png", "Motor power (after Fig. 9)", "motor power tau x omega [W]",
           [(power, None, {})])

    fig, ax = plt.subplots(figsize=(7, 4))
    ax.bar([h.hop for h in hops], [h.motor_energy for h in hops])
    ax.set_xlabel("hop"), ax.set_ylabel("energy added in stance [J]")
    ax.set_title("Energy added by the motor during each stance (after Fig. 10)")
    save(fig, "energy_per_stance.png")

    series("elastic_energy.png", "Elastic energy in the leg spring (after Fig. 11)",
           "spring energy [J]", [(spring, None, {})])

    fig, ax = plt.subplots(figsize=(7, 5))
    w = np.linspace(-1.2 * prm.omega_hat, 1.2 * prm.omega_hat, 200)
    lim = np.array([model.torque_limits(v, prm) for v in w])
    ax.plot(w, lim[:, 1], "k", lw=1, label="eq. 3 envelope")
    ax.plot(w, lim[:, 0], "k", lw=1)
    ax.plot(run.omega, run.tau, ".", ms=1.5, alpha=0.5, label="run (applied)")
    ax.set_xlabel("motor speed omega [rad/s]"), ax.set_ylabel("torque [Nm]")
    ax.set_title("Torque-speed plane (after Figs. 2-3)")
    ax.legend(loc="lower left", fontsize=8)
    save(fig, "torque_speed.png")

    v = np.array([-h.touchdown_velocity for h in hops])
    fig, ax = plt.subplots(figsize=(5.5, 5))
    ax.plot(v[:-1], v[1:], "o-", ms=3, lw=0.6, label="hop j -> j+1")
    lo_, hi_ = v.min() * 0.95, v.max() * 1.05
    ax.plot([lo_, hi_], [lo_, hi_], "k--", lw=0.8, label="identity")
    if len(v) >= 4:
        k, c = np.polyfit(v[:-1], v[1:], 1)
        if abs(1 - k) > 1e-9:
            fp = c / (1 - k)
            ax.plot([fp], [fp], "o", color="C3", label=f"fixed point {fp:.3f} m/s (slope {k:.2f})")
    ax.set_xlabel("touchdown speed, hop j [m/s]"), ax.set_ylabel("hop j+1 [m/s]")
    ax.set_title("Return map of touchdown velocities")
    ax.legend(fontsize=8)
    save(fig, "return_map.png")
    return names


def _index(out: Path, run: Run, hops: list[Hop], comparison: list[dict],
           figures: list[str]) -> None:
    rows = "".join(
        f"<tr><td>{h.hop}</td><td>{h.t_touchdown:.3f}</td><td>{h.touchdown_velocity:.3f}</td>"
        f"<td>{h.liftoff_velocity:.3f}</td><td>{h.stance_duration:.3f}</td>"
        f"<td>{h.flight_duration:.3f}</td><td>{h.apex_height - run.params.l0:.4f}</td>"
        f"<td>{h.motor_energy:.2f}</td><td>{h.mean_stance_power:.1f}</td>"
        f"<td>{h.peak_power:.1f}</td><td>{h.peak_torque:.2f}</td></tr>" for h in hops)
    worst = max((abs(c["apex_diff"]) for c in comparison), default=float("nan"))
    imgs = "".join(f'<figure><img src="{f}" width="640"><figcaption>{f}</figcaption></figure>'
                   for f in figures)
    (out / "index.html").write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>hopper run</title>"
        "<style>body{font-family:sans-serif}td,th{padding:2px 8px;text-align:right}"
        "figure{display:inline-block;margin:6px}</style></head><body>"
        f"<h1>Hopping run ({run.plant})</h1><p>{len(hops)} hops from the sensor stream; "
        f"largest apex difference to the controller's own summaries: {worst * 1e3:.2f} mm</p>"
        "<table><tr><th>hop</th><th>t_td s</th><th>v_td m/s</th><th>v_lo m/s</th>"
        "<th>stance s</th><th>flight s</th><th>apex-l0 m</th><th>E J</th><th>P mean W</th>"
        f"<th>P peak W</th><th>tau peak Nm</th></tr>{rows}</table>{imgs}</body></html>")
