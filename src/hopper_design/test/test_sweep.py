import csv
import math

import numpy as np
import pytest

from hopper_design.sweep import SweepError, evaluate, grid, heatmaps, parse_axis, return_time, run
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
    rows, n = run(points, tmp_path, PRM, GAINS, 0.70, 6.0, workers=1, stop_after=4)
    assert n == 4 and len(rows) == 4
    with open(tmp_path / "sweep.csv", "a") as fh:
        fh.write("1.4,120.0,1,0.1")  # a line torn by the interruption
    rows, n = run(points, tmp_path, PRM, GAINS, 0.70, 6.0, workers=2)
    assert n == 2 and len(rows) == 6  # only the two missing points were computed
    fresh, _ = run(points, tmp_path / "fresh", PRM, GAINS, 0.70, 6.0, workers=2)
    with open(tmp_path / "sweep.csv") as a, open(tmp_path / "fresh" / "sweep.csv") as b:
        resumed, whole = list(csv.DictReader(a)), list(csv.DictReader(b))
    order = lambda rs: sorted(rs, key=lambda r: (float(r["taubar"]), float(r["kp"])))  # noqa: E731
    assert order(resumed) == order(whole)  # identical results, nothing lost or duplicated
    assert heatmaps(resumed, [parse_axis("taubar=1.0:1.4:3"), parse_axis("kp=80,120")],
                    tmp_path / "map.png").stat().st_size > 10_000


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


def test_a_dask_cluster_gives_the_same_rows_as_local_processes(tmp_path):
    from distributed import LocalCluster

    points = grid([parse_axis("taubar=1.1,1.3"), parse_axis("kd=8,12")])
    local, _ = run(points, tmp_path / "local", PRM, GAINS, 0.70, 5.0, workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        dask_rows, n = run(points, tmp_path / "dask", PRM, GAINS, 0.70, 5.0,
                           scheduler=cluster.scheduler_address)
    assert n == 4

    def text(rows):  # as the CSV holds them
        return sorted(tuple(str(r[k]) for k in sorted(r)) for r in rows)

    with open(tmp_path / "local" / "sweep.csv") as a, open(tmp_path / "dask" / "sweep.csv") as b:
        assert text(csv.DictReader(a)) == text(csv.DictReader(b))  # identical results
