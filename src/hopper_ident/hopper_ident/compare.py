"""Model against measurement: replay a recorded run and tabulate the error of every hop.

Two replays play the recorded torque into the model: one from the state of the first samples for
the whole run (the paper's validation, Figs. 4-7), and one restarted from the measured state at
every apex, so that each hop's error is that hop's own.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hopper_ident.analysis import Hop, hop_table
from hopper_ident.replay import (
    Recording,
    Trace,
    local_state,
    replay,
    require_hops,
    torque_lag,
    with_lag,
)
from hopper_ident.report import finish_figure
from hopper_sim import model
from hopper_sim.model import Phase, State
from hopper_sim.params import HopperParams

UNACTUATED = 1e-3  # Nm: a run whose torque never exceeds this is unactuated (Figs. 4-5)


@dataclass
class HopError:
    hop: int
    t_touchdown: float           # s, measured
    apex_measured: float         # m above l0
    apex_model: float
    apex_error: float            # m, model - measured
    stance_measured: float       # s
    stance_model: float
    stance_error: float
    v_td_measured: float         # m/s
    v_td_model: float
    v_td_error: float


def measured_hops(rec: Recording, params: HopperParams) -> list[Hop]:
    power = np.concatenate([rec.u, rec.u[-1:]]) * rec.omega
    decel = params.g + params.F_z / params.m_bnt
    return hop_table(rec.t, rec.phase, rec.z, rec.zdot, power, power, settle=15, g=decel)


def model_hops(tr: Trace, params: HopperParams) -> list[Hop]:
    power = tr.tau * tr.pdot / params.r
    return hop_table(tr.t, tr.phase, tr.z, tr.zdot, power, tr.tau)


def match(measured: list[Hop], modelled: list[Hop], l0: float) -> list[HopError]:
    """Pair hops by touchdown time (within 0.1 s) and difference them."""
    rows = []
    for h in measured:
        best = min(modelled, key=lambda s: abs(s.t_touchdown - h.t_touchdown), default=None)
        if best is None or abs(best.t_touchdown - h.t_touchdown) > 0.1:
            continue
        rows.append(HopError(
            h.hop, h.t_touchdown, h.apex_height - l0, best.apex_height - l0,
            best.apex_height - h.apex_height, h.stance_duration, best.stance_duration,
            best.stance_duration - h.stance_duration, h.touchdown_velocity,
            best.touchdown_velocity, best.touchdown_velocity - h.touchdown_velocity))
    return rows


def replay_run(rec: Recording, params: HopperParams, per_hop: bool = False) -> Trace:
    """The whole run replayed: from its first samples, or restarted at every apex."""
    if not per_hop:
        return replay(params, rec, 0, len(rec.t) - 1, local_state(rec, 0, params),
                      Phase(int(rec.phase[0])))
    segs = require_hops(rec, 1)
    parts = [replay(params, rec, a, b, local_state(rec, a, params)) for a, b in segs]
    cat = {k: np.concatenate([getattr(parts[0], k)[:1]] + [getattr(p, k)[1:] for p in parts])
           for k in ("t", "z", "zdot", "p", "pdot", "phase", "tau")}
    return Trace(**cat)


def measured_energy(rec: Recording, params: HopperParams) -> np.ndarray:
    return np.array([model.total_energy(State(z, zd, p, om * params.r), Phase(int(f)), params)
                     for z, zd, p, om, f in zip(rec.z, rec.zdot, rec.p, rec.omega, rec.phase)])


def compare(rec: Recording, params: HopperParams, out: Path) -> dict:
    """Both replays, their per-hop errors (CSV) and the figure; returns them with a summary.

    The run replay is open loop for the whole run, so the controller's feedback that kept the
    real hops regular is missing: small differences in touchdown time grow from hop to hop even
    for an exact model. The restarted replay shows each hop's own error."""
    lag, lag_errors = torque_lag(rec, params, require_hops(rec, 1))
    rec = with_lag(rec, lag)
    out.mkdir(parents=True, exist_ok=True)
    measured = measured_hops(rec, params)
    result: dict = {"actuated": bool(np.max(np.abs(rec.u)) > UNACTUATED), "lag": lag,
                    "lag_errors": lag_errors}
    for key, per_hop in (("run", False), ("per_hop", True)):
        tr = replay_run(rec, params, per_hop)
        errors = match(measured, model_hops(tr, params), params.l0)
        sel = np.searchsorted(rec.t, tr.t)
        result[key] = {"trace": tr, "errors": errors,
                       "rms_z": float(np.sqrt(np.mean((tr.z - rec.z[sel]) ** 2)))}
        if errors:
            with open(out / f"hop_errors_{key}.csv", "w", newline="") as fh:
                w = csv.DictWriter(fh, fieldnames=list(asdict(errors[0])))
                w.writeheader()
                for e in errors:
                    w.writerow(asdict(e))
    result["figure"] = _figure(rec, result["run"]["trace"], result["per_hop"]["trace"], params,
                               out / "compare.png", result["actuated"])
    return result


def _figure(rec: Recording, run: Trace, per_hop: Trace, params: HopperParams, path: Path,
            actuated: bool) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    which = "actuated (after Figs. 6-7)" if actuated else "unactuated (after Figs. 4-5)"
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(rec.t, rec.z, lw=1.0, color="C0", label="measured")
    ax[0].plot(run.t, run.z, lw=0.8, ls="--", color="C1", label="model, from the first samples")
    ax[0].plot(per_hop.t, per_hop.z, lw=0.8, ls=":", color="C2",
               label="model, restarted at every apex")
    ax[0].axhline(params.l0, color="k", lw=0.5, ls=":")
    ax[0].set_ylabel("body height z [m]")
    ax[0].set_title(f"Model against measurement, {which}; recorded torque played in")
    ax[1].plot(rec.t, measured_energy(rec, params), lw=1.0, color="C0",
               label="measured (estimated state)")
    ax[1].plot(run.t, run.energy(params), lw=0.8, ls="--", color="C1", label="model, run")
    ax[1].plot(per_hop.t, per_hop.energy(params), lw=0.8, ls=":", color="C2",
               label="model, per hop")
    ax[1].set_ylabel("total energy [J]")
    return finish_figure(fig, ax, path)
