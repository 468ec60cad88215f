import io
import math
import re

import numpy as np
import pytest

from hopper_design.sweep import (
    FIRST_LOOK,
    HOLD,
    SweepError,
    bar,
    evaluate,
    evaluate_batch,
    grid,
    heatmaps,
    parse_axis,
    read_rows,
    return_time,
    return_times,
    run,
)
from hopper_sim.law_config import LawConfig
from hopper_sim.params import HopperParams
from hopper_sim.stability import cycle_for_paper_law

PRM, GAINS = HopperParams(), LawConfig(taubar=1.2, kp=80.0, kd=10.0)


def test_a_point_agrees_with_the_stability_analysis_and_the_simulation():
    row = evaluate({"taubar": 1.2}, PRM, GAINS, 0.70, 15.0)
    cyc = cycle_for_paper_law(PRM, 1.2, 80.0, 10.0)
    assert row["status"] == "ok" and row["stable"] == 1 and row["settled"] == 1
    assert row["max_floquet"] == pytest.approx(np.max(np.abs(cyc.multipliers)), rel=1e-6)
    assert row["apex_above_l0"] == pytest.approx(cyc.apex_height - PRM.l0, abs=2e-3)


def test_a_stiffer_flight_pd_returns_the_nut_sooner_and_lowers_the_minimum_height():
    slow = evaluate({"kp": 60.0}, PRM, GAINS, 0.70, 10.0)
    fast = evaluate({"kp": 160.0}, PRM, GAINS, 0.70, 10.0)
    assert fast["return_time"] < slow["return_time"]
    assert fast["min_hop_height"] < slow["min_hop_height"]
    # the minimum height is the apex of a flight exactly as long as the return
    assert fast["min_hop_height"] == pytest.approx(PRM.g * fast["return_time"] ** 2 / 8)
    home = return_time(PRM, LawConfig(taubar=1.2, kp=160.0, kd=10.0), 0.0, 0.0)
    assert home == 0.0  # already home


def test_an_invalid_point_is_a_row_not_a_crash():
    row = evaluate({"taubar": 2.5}, PRM, GAINS, 0.70, 5.0)
    assert row["status"].startswith("invalid: taubar = 2.5") and math.isnan(row["max_floquet"])


def test_an_interrupted_sweep_resumes_without_recomputing(tmp_path):
    points = grid([parse_axis("taubar=1.0:1.4:3"), parse_axis("kp=80,120")])
    assert len(points) == 6
    res = run(points, tmp_path, PRM, GAINS, 0.70, 6.0, workers=1, stop_after=4, chunk=3)
    assert res.computed == 4 and res.rows == 4
    with open(tmp_path / "sweep.csv", "a") as fh:
        fh.write("1.4,120.0,1,0.1")  # a line torn by the interruption
    res = run(points, tmp_path, PRM, GAINS, 0.70, 6.0, workers=2)
    assert res.computed == 2 and res.rows == 6  # only the two missing points were computed
    fresh = run(points, tmp_path / "fresh", PRM, GAINS, 0.70, 6.0, workers=2)
    assert (fresh.stable, fresh.settled) == (res.stable, res.settled)
    resumed, whole = list(read_rows(tmp_path / "sweep.csv")), list(read_rows(
        tmp_path / "fresh" / "sweep.csv"))
    order = lambda rs: sorted(rs, key=lambda r: (float(r["taubar"]), float(r["kp"])))  # noqa: E731
    assert len(resumed) == 6 and order(resumed) == order(whole)  # nothing lost or duplicated
    assert heatmaps(res.cells.values(), [parse_axis("taubar=1.0:1.4:3"),
                                         parse_axis("kp=80,120")],
                    tmp_path / "map.png").stat().st_size > 10_000


def _kind(status: str) -> str:
    """A status without its numbers (a diverging Newton search reports where it went)."""
    return re.sub(r"-?\d[\d.e+-]*", "#", status)


def test_the_batch_gives_the_rows_of_the_single_run_path():
    points = [{"taubar": t, "kp": k} for t in (0.9, 1.2, 1.3) for k in (40.0, 80.0)]
    points.append({"taubar": 2.5, "kp": 80.0})  # beyond the stall torque: invalid
    batch = evaluate_batch(points, PRM, GAINS, 0.70, 15.0)
    single = [evaluate(p, PRM, GAINS, 0.70, 15.0) for p in points]
    kinds = {_kind(r["status"]) for r in single}
    assert {"ok", "no cycle: no steady hopping with taubar # Nm, kp #, kd #",
            "no cycle: touchdown velocity # m/s is not falling"} <= kinds  # the cases covered
    assert single[-1]["status"].startswith("invalid: taubar = 2.5")
    for a, b in zip(single, batch):
        assert _kind(a["status"]) == _kind(b["status"]), (a, b)
        for k in ("settled", "stable"):
            assert a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])), (k, a, b)
        for k, rel in (("apex_above_l0", 1e-9), ("stance_time", 1e-9), ("energy_per_hop", 1e-9),
                       ("mean_stance_power", 1e-9), ("max_floquet", 1e-6),
                       ("return_time", 0.0), ("min_hop_height", 1e-12)):
            assert b[k] == pytest.approx(a[k], rel=rel, nan_ok=True), (k, a, b)


def test_the_progress_bar_says_points_per_second_and_the_time_left():
    out = io.StringIO()
    bar(60, 100, 20, 4.0, stream=out)  # 40 points were there before; 20 computed in 4 s
    assert "60/100 points, 5 points/s" in out.getvalue()
    assert "about 8 s left" in out.getvalue()


@pytest.mark.parametrize("text, message", [
    ("taubar", "expected NAME=LO:HI:N"), ("mass=1:2:3", "unknown parameter"),
    ("kp=1:2:0", "N >= 1"),
])
def test_bad_axes_say_what_is_wrong(text, message):
    with pytest.raises(SweepError, match=message):
        parse_axis(text)


def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "hopper_bringup.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_the_sweep_and_design_commands_as_a_user_runs_them(tmp_path):
    res = _cli("sweep", "--grid", "taubar=1.1,1.3", "--grid", "kp=80,120", "--duration", "5",
               "--out", str(tmp_path / "sw"))
    assert res.returncode == 0, res.stderr
    assert "4 points (4 computed now" in res.stdout and (tmp_path / "sw" / "sweep.png").exists()
    again = _cli("sweep", "--grid", "taubar=1.1,1.3", "--grid", "kp=80,120", "--duration", "5",
                 "--out", str(tmp_path / "sw"))
    assert "(0 computed now, 4 from an earlier run" in again.stdout, again.stdout
    bad = _cli("sweep", "--grid", "kp=80", "--grid", "kp=90", "--out", str(tmp_path / "x"))
    assert bad.returncode == 2 and "each parameter once" in bad.stderr
    res = _cli("design", "--out", str(tmp_path / "d"))
    assert res.returncode == 0, res.stderr
    assert "with the paper's screw" in res.stdout and "brushless 100 W" in res.stdout
    assert (tmp_path / "d" / "design.csv").read_text().count("\n") == 145
    (tmp_path / "bad.yaml").write_text("motors: []\n")
    res = _cli("design", str(tmp_path / "bad.yaml"))
    assert res.returncode == 2 and "hopper design: error" in res.stderr


def test_a_dask_cluster_gives_the_same_rows_as_a_local_run(tmp_path):
    from distributed import LocalCluster

    points = grid([parse_axis("taubar=1.1,1.3"), parse_axis("kd=8,12,16")])
    run(points, tmp_path / "local", PRM, GAINS, 0.70, 5.0, workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        res = run(points, tmp_path / "dask", PRM, GAINS, 0.70, 5.0,
                  scheduler=cluster.scheduler_address, chunk=2)  # three tasks of two points
    assert res.computed == 6

    def text(rows):  # as the CSV holds them
        return sorted(tuple(str(r[k]) for k in sorted(r)) for r in rows)

    assert text(read_rows(tmp_path / "local" / "sweep.csv")) == text(
        read_rows(tmp_path / "dask" / "sweep.csv"))  # identical results


def test_the_batched_return_time_is_the_single_search_tick_for_tick():
    cases = [(160.0, 10.0, 0.0, 0.0),     # home already
             (80.0, 10.0, 0.012, 0.4), (40.0, 1.0, 0.015, 0.6),  # underdamped: back, out, back
             (160.0, 0.5, 0.015, -0.3), (2.0, 10.0, 0.012, 0.4),  # late: 2.8 s
             # back 13 and 43 ms before the coarse samples' first stretch ends: still back at
             # its end, but not yet for HOLD, so found only in the next stretch
             (27.28, 10.0, 0.012, 0.4), (28.62, 10.0, 0.012, 0.4),
             (0.5, 10.0, 0.02, 0.4)]      # not within the search's 3 s
    gains = [LawConfig(taubar=1.2, kp=kp, kd=kd) for kp, kd, _, _ in cases]
    single = [return_time(PRM, g, p, v) for g, (_, _, p, v) in zip(gains, cases)]
    batch = return_times([PRM] * len(cases), gains, np.array([c[2] for c in cases]),
                         np.array([c[3] for c in cases]))
    assert single[0] == 0.0 and math.isinf(single[-1]) and single[4] > 2.5
    assert all(FIRST_LOOK - HOLD < t < FIRST_LOOK for t in single[5:7])
    assert batch.tolist() == single


def _sigint_as_in_a_terminal() -> None:
    """In the child: SIGINT's default action, as a shell gives a command it runs in the
    foreground (./hopper test runs these tests in the background, where the shell ignores
    SIGINT for them, and the child would inherit that)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_an_interrupted_sweep_says_how_many_points_it_holds(tmp_path):
    """Ctrl-C mid-sweep: no traceback, exit 130, and the count said is the CSV's complete rows
    (the next run resumes from them: test_an_interrupted_sweep_resumes_without_recomputing). 90,000
    points take minutes: the signal comes long before the end, however slow the host."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "sw"
    proc = subprocess.Popen([sys.executable, "-m", "hopper_bringup.cli", "sweep", "--grid",
                             "taubar=0.9:1.6:300", "--grid", "kp=40:160:300", "--duration", "4",
                             "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_sigint_as_in_a_terminal)
    try:
        csv = out / "sweep.csv"
        end = time.monotonic() + 240  # wall clock: the first chunk, on however slow a host
        while time.monotonic() < end and proc.poll() is None:
            if csv.exists() and csv.read_text().count("\n") > 64:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        _stdout, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "hopper sweep: interrupted; " in err, err[-2000:]
    done = int(err.split(" holds ")[1].split(" of the 90000 points")[0])
    assert 64 <= done < 90_000
    assert csv.read_bytes().count(b"\n") - 1 == done
