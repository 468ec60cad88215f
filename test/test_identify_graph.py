"""``./hopper identify`` and ``./hopper compare`` on bags recorded through the real graph: the
simulator with non-default friction and damping, and the hardware driver with the emulator."""

import csv
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from graph_harness import EMULATED_BOARD, REALTIME, board_stalls, run_cli

TRUE = {"F_p": 3.5, "F_z": 2.5, "F_a": 1.0, "c": 8.0}  # none of them Table 1's


def _config(tmp: Path) -> Path:
    from hopper_bringup.config import default_config

    data = yaml.safe_load(default_config().read_text())
    data["/**"]["ros__parameters"].update(TRUE)
    path = tmp / "friction.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ident")
    bag = tmp / "sim"
    # composed (one process starts sooner): a lockstep run records the same streams as with
    # separate processes (test_exact_lockstep_graph), and what is tested here is the bag
    res = run_cli(["run", "--params", str(_config(tmp)), "--duration", "4", "--record",
                   str(bag), "--wall-limit", "200", "--compose"])
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    return bag


def test_identify_recovers_friction_and_damping_from_a_simulator_bag(sim_bag, tmp_path):
    out = tmp_path / "identified.yaml"
    res = run_cli(["identify", str(sim_bag), "--fit", "Fp,Fz,Fa,c", "--max-hops", "3",
                   "--out", str(out)], timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "recorded by the simulator" in res.stdout and "not identifiable" not in res.stdout
    assert "the simulator that recorded this bag used F_p = 3.5 (model 5)" in res.stderr
    section = yaml.safe_load(out.read_text())["/**"]["ros__parameters"]
    for name, truth in TRUE.items():
        assert abs(section[name] - truth) < 0.05 * truth, (name, section[name], truth)
    assert out.with_suffix(".png").stat().st_size > 10_000
    # the identified model explains the bag: each hop replayed within a millimetre
    cmp_dir = tmp_path / "cmp"
    res = run_cli(["compare", str(sim_bag), "--params", str(out), "--out", str(cmp_dir)])
    assert res.returncode == 0, res.stderr[-2000:]
    with open(cmp_dir / "hop_errors_per_hop.csv") as fh:
        errors = [abs(float(r["apex_error"])) for r in csv.DictReader(fh)]
    assert len(errors) >= 5 and max(errors) < 1e-3, errors
    res = run_cli(["compare", str(sim_bag), "--out", str(tmp_path / "cmp0")])  # Table 1
    with open(tmp_path / "cmp0" / "hop_errors_per_hop.csv") as fh:
        errors0 = [abs(float(r["apex_error"])) for r in csv.DictReader(fh)]
    assert max(errors0) > 2 * max(errors), (errors0, errors)


STALLED = 0.05  # s: the emulated board's loop stalled this long in all during a recording


def _record_hardware_bag(tmp: Path, cfg: Path) -> tuple[Path, str]:
    """A 4 s bag of ``./hopper run --plant hardware --arm --record`` against the emulated
    board (ASCII 0.5.6) in ``tmp``: the bag, and the emulator's output."""
    link = tmp / "odrive"
    log = open(tmp / "emulator.log", "wb")
    emu = subprocess.Popen([sys.executable, "-m", "hopper_hw.emulator", *EMULATED_BOARD,
                            "--params", str(cfg), "--link", str(link)], stdout=log,
                           stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 30
        while not link.exists() and time.monotonic() < end:
            time.sleep(0.05)
        bag = tmp / "hw"
        res = run_cli(["run", "--plant", "hardware", "--port", str(link), "--arm", "--params",
                       str(cfg), "--duration", "4", "--record", str(bag)])
        assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    finally:
        emu.terminate()
        emu.wait(10)
        log.close()
    return bag, (tmp / "emulator.log").read_text()


def _driver_count(bag: Path, key: str) -> int:
    """The hardware driver's count ``key`` in its last /diagnostics report in ``bag``."""
    from mcap_ros2.reader import read_ros2_messages

    from hopper_bag.repair import find_mcap

    last = None
    for m in read_ros2_messages(str(find_mcap(bag)), topics=["/diagnostics"]):
        for st in m.ros_msg.status:
            if st.name == "hopper/driver":
                last = {kv.key: kv.value for kv in st.values}
    assert last is not None, f"{bag}: no report of the driver"
    return int(last[key])


def _replay_error(bag: Path, cfg: Path, out: Path) -> tuple[float, str]:
    """``./hopper compare`` of ``bag`` on its own model: the body height's RMS error [mm]
    with the hops restarted at every apex, and the line that says it."""
    res = run_cli(["compare", str(bag), "--params", str(cfg), "--out", str(out)])
    assert res.returncode == 0 and "restarted every apex" in res.stdout, res.stderr[-2000:]
    line = next(ln for ln in res.stdout.splitlines() if "restarted every apex" in ln)
    return float(line.split("RMS error")[1].split("mm")[0]), line


@REALTIME
def test_identify_works_unchanged_on_a_hardware_driver_bag(tmp_path):
    """Identification and replay on a bag of the hardware driver and the emulated board. The
    driver notes when it wrote each torque, and the replay plays each from then on: with the
    emulator's own model, the hops restarted at their apexes retrace it to a fraction of a
    millimetre on a quiet machine (0.2-0.3 mm). The same bag replayed with every torque 10 %
    low is off by 2.1 mm, with the sign turned by 13 mm (writes taken 10 ms late: 0.9 mm,
    which this does not tell apart). The board runs in real time beside the driver: where its
    own loop stalls (the host did not run it, then it caught up), a torque line waits in the
    pty and acts later than the driver wrote it, which moves its physics off the record (1.09
    and 2.23 mm in fresh clones on a slowed machine). A recording whose replay misses the
    bound while the board's loop stalled STALLED in all is made again once; where both were so,
    the bound is skipped with their figures, every other check made."""
    from hopper_bringup.config import default_config
    from hopper_ident.analysis import load

    cfg = _config(tmp_path)
    tried = []
    for attempt in range(2):
        tmp = tmp_path / f"try{attempt}"
        tmp.mkdir()
        bag, emu_log = _record_hardware_bag(tmp, cfg)
        rms_mm, line = _replay_error(bag, cfg, tmp / "c")
        stalls = board_stalls(emu_log)
        assert stalls, emu_log
        if rms_mm < 1.6 or stalls[1] * 1e-3 < STALLED:
            break
        tried.append(f"try {attempt + 1}: {line.strip()}, the board's loop stalled "
                     f"{stalls[0]} times, {stalls[1]} ms in all")
    out = tmp_path / "hw.yaml"
    res = run_cli(["identify", str(bag), "--max-hops", "3", "--out", str(out)], timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert "(hardware)" in res.stdout and "residual RMS" in res.stdout
    text = out.read_text()
    fitted = yaml.safe_load(text)["/**"]["ros__parameters"]
    base = yaml.safe_load(default_config().read_text())["/**"]["ros__parameters"]
    notes = {ln.split()[1]: ln for ln in text.splitlines() if ln.startswith("#   ")}
    for name in TRUE:  # estimated, or left as it was with the reason in the file
        flagged = "NOT IDENTIFIABLE" in notes[name]
        assert flagged == (fitted[name] == base[name]), (name, notes[name], fitted[name])
    # every write recorded, in order, or in the recorder's account of what it lost (a recorder
    # starved of CPU time beside the run falls behind): at least as many as the driver had
    # counted at its last report in the bag (1 Hz). Realtime: their number follows the load (a
    # quiet 4 s run: 2,220 writes for 2,512 samples; beside two busy loops: 1,971 for 2,157;
    # fewer than 702 for 2,807 in a loaded CI run)
    run = load(bag)
    counted = _driver_count(bag, "torques_written")
    lost = run.lost["/hopper/applied_torque"].lost if "/hopper/applied_torque" in run.lost else 0
    assert counted > 0 and run.applied is not None and len(run.applied) + lost >= counted, \
        (counted, None if run.applied is None else len(run.applied), lost, len(run.t))
    # on the samples' clock: a write answers a sample, though the recorder may have matched
    # the sensor stream a little after the write stream (beside two busy loops the first
    # write came 2 ms before the first sample recorded); a clock mix-up is off by far more
    assert run.t[0] - 0.1 <= run.applied[0, 0] and run.applied[-1, 0] <= run.t[-1] + 0.1
    assert np.all(np.diff(run.applied[:, 0]) >= 0)
    if len(tried) == 2:
        pytest.skip("the replay bound: the emulated board's loop stalled in both recordings, "
                    f"so its physics left the record: {'; '.join(tried)}")
    assert rms_mm < 1.6, (line, tried)


def test_identify_says_what_a_bag_lacks(tmp_path):
    from hopper_bag.writer import BagWriter

    bag = tmp_path / "empty"
    w = BagWriter(bag)
    w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    w.close()
    for cmd in ("identify", "compare"):
        res = run_cli([cmd, str(bag)])
        assert res.returncode == 2 and "no /hopper/sensors messages" in res.stderr, res.stderr
    res = run_cli(["identify", str(bag), "--fit", "F_p,mass"])
    assert res.returncode == 2 and "unknown parameter(s) mass" in res.stderr
    res = run_cli(["identify", str(tmp_path / "nothing")])
    assert res.returncode == 2 and "no such bag" in res.stderr, res.stderr
    res = run_cli(["analyze", str(tmp_path / "nothing")])
    assert res.returncode == 2 and "no such bag" in res.stderr, res.stderr


def test_identify_refuses_a_run_too_short_to_fit(tmp_path):
    bag = tmp_path / "short"
    res = run_cli(["run", "--duration", "1.0", "--record", str(bag), "--compose"])
    assert res.returncode == 0, res.stderr[-2000:]
    res = run_cli(["identify", str(bag)])
    assert res.returncode == 2 and "needs at least 3" in res.stderr, res.stderr
