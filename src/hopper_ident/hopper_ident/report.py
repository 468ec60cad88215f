"""What ``identify`` writes: the identified configuration (YAML) and a before/after figure."""

from __future__ import annotations

import datetime
from pathlib import Path

import numpy as np
import yaml

from hopper_ident.identify import FitResult
from hopper_ident.replay import Recording, local_state, safe_replay, with_lag
from hopper_sim.model import State
from hopper_sim.params import HopperParams


def write_yaml(out: Path, base_cfg: Path, fit: FitResult, bag: str) -> None:
    """The base configuration with the estimates in place, so plant and controller load it.

    A parameter goes where the base file sets it (the wildcard section in the embedded
    configuration), so every node still sees the same robot."""
    data = yaml.safe_load(Path(base_cfg).read_text()) or {}
    sections = [k for k, v in data.items() if isinstance(v, dict) and "ros__parameters" in v]
    if not sections:  # a flat file of model parameters
        data = {"/**": {"ros__parameters": dict(data)}}
        sections = ["/**"]
    for name, value in fit.estimate.items():
        if name in fit.not_identifiable:
            continue  # keep what the base file says; the comment above says why
        hits = [s for s in sections if name in data[s]["ros__parameters"]]
        for s in hits or ["/**"]:
            data.setdefault(s, {"ros__parameters": {}})["ros__parameters"][name] = float(value)
    lines = [f"# Identified by ./hopper identify from {bag} on "
             f"{datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC",
             f"# starting from {base_cfg}; {fit.hops} hops, residual RMS z "
             f"{fit.rms_after[0] * 1e3:.4f} mm, p {fit.rms_after[1] * 1e3:.5f} mm"]
    for n in fit.names:
        lo, hi = fit.ci95[n]
        note = (f"  NOT IDENTIFIABLE, left at {fit.start[n]:.6g}: {fit.not_identifiable[n]}"
                if n in fit.not_identifiable else "")
        lines.append(f"#   {n} = {fit.estimate[n]:.6g}, 95 % interval [{lo:.6g}, {hi:.6g}]"
                     f" (start {fit.start[n]:.6g}){note}")
    out.write_text("\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False))


def before_after_figure(rec: Recording, start: HopperParams, fit: FitResult,
                        path: Path) -> Path:
    """Body-height error of every hop's replay, with the start and the identified parameters."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    after = start.replace(**{k: v for k, v in fit.estimate.items()
                             if k not in fit.not_identifiable})
    rec = with_lag(rec, fit.lag)
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax[0].plot(rec.t, rec.z, lw=1.0, color="C0", label="measured")
    for j, (a, b) in enumerate(fit.segments):
        before = safe_replay(start, rec, a, b, local_state(rec, a, start))
        x0 = fit.x0[j] if fit.x0 is not None else np.array(local_state(rec, a, after))
        good = safe_replay(after, rec, a, b, State.from_array(x0))
        for tr, color, label in ((before, "C3", "model, start parameters"),
                                 (good, "C2", "model, identified")):
            if tr is None:
                continue
            lab = label if j == 0 else None
            ax[0].plot(tr.t, tr.z, lw=0.7, ls="--", color=color, label=lab)
            ax[1].plot(tr.t, (tr.z - rec.z[a:b + 1]) * 1e3, lw=0.7, color=color, label=lab)
    ax[0].set_ylabel("body height z [m]")
    ax[0].set_title("Identification: every fitted hop replayed with the recorded torque")
    ax[1].set_ylabel("model - measured z [mm]")
    return finish_figure(fig, ax, path)


def finish_figure(fig, axes, path: Path) -> Path:
    """Shared time axis label, legends, layout; saved and closed."""
    import matplotlib.pyplot as plt

    axes[-1].set_xlabel("time [s]")
    for a in axes:
        a.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
