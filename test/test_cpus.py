"""CPU placement (the nodes' ``cpus`` parameter and ``./hopper run --cpus``) and the launcher's
end-of-run lines."""

import os
import tempfile
import time
from pathlib import Path

import pytest
from graph_harness import Graph, run_cli

from hopper_bringup.launcher import node_specs, placement, runs_lockstep, write_overrides
from hopper_runtime.sched import cpu_text, parse_cpus

ALLOWED = sorted(os.sched_getaffinity(0))
TWO = pytest.mark.skipif(len(ALLOWED) < 2, reason="needs two CPUs")


def _wait_for_log(p, text: str, timeout: float = 30.0) -> None:
    """Until the node's log says ``text`` (or it exits, or the timeout passes)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and text not in p.stderr():
        assert p.popen.poll() is None, p.stderr()
        time.sleep(0.1)


def test_cpu_lists_read_like_taskset():
    first = ALLOWED[0]
    assert parse_cpus("") is None and parse_cpus("  ") is None
    assert parse_cpus(str(first)) == {first}
    assert parse_cpus(cpu_text(ALLOWED)) == set(ALLOWED)
    assert cpu_text([0, 1, 2, 5, 7, 8]) == "0-2,5,7-8"
    for bad in ("99", "a", "1-0", "0,", "-1", "0-99"):
        with pytest.raises(ValueError, match=rf"cpus = '{bad}': allowed: CPUs of "
                           rf"{cpu_text(ALLOWED)}"):
            parse_cpus(bad)


def _placed(specs: list[dict]) -> dict[str, str | None]:
    return {s["name"]: s["parameters"][1].get("cpus") for s in specs}


@TWO
def test_auto_puts_the_lockstep_chain_on_one_cpu_and_the_rest_elsewhere(tmp_path):
    from hopper_bringup.config import default_config

    cfg = default_config()
    assert runs_lockstep(cfg)
    chain, rest = placement("auto")
    assert chain == str(ALLOWED[-1]) and parse_cpus(rest) == set(ALLOWED[:-1])
    assert placement("none") == ("", "")
    assert placement(str(ALLOWED[0])) == (str(ALLOWED[0]), "")
    assert _placed(node_specs(cfg, "paper", 1)) == {
        "plant": chain, "estimator": chain, "controller": chain}
    assert set(_placed(node_specs(cfg, "paper", 1, cpus="none")).values()) == {None}


def test_auto_leaves_realtime_and_recorded_graphs_to_the_kernel(tmp_path):
    """Realtime (the simulator's timing_mode, or the hardware driver) and recording: no pinning
    by auto; an explicit list still pins the chain."""
    from hopper_bringup.config import default_config

    rt = tmp_path / "rt.yaml"
    rt.write_text("plant:\n  ros__parameters:\n    timing_mode: realtime\n")
    assert not runs_lockstep(rt) and not runs_lockstep(default_config(), plant="hardware")
    assert placement("auto", lockstep=False) == ("", "")
    assert set(_placed(node_specs(rt, "paper", 1)).values()) == {None}
    assert set(_placed(node_specs(default_config(), "paper", 1, plant="hardware",
                                  port="/dev/null")).values()) == {None}
    assert placement("auto", recording=True) == ("", "")
    assert set(_placed(node_specs(default_config(), "paper", 1,
                                  record=tmp_path / "bag")).values()) == {None}
    first = str(ALLOWED[0])
    assert _placed(node_specs(rt, "paper", 1, cpus=first)) == {
        "plant": first, "estimator": first, "controller": first}


def _threads_cpus(pid: int) -> set[str]:
    lists = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        for line in Path(f"/proc/{pid}/task/{tid}/status").read_text().splitlines():
            if line.startswith("Cpus_allowed_list:"):
                lists.add(line.split(":")[1].strip())
    return lists


@TWO
def test_a_nodes_cpus_parameter_pins_all_its_threads():
    from hopper_bringup.config import default_config

    g = Graph(Path(tempfile.mkdtemp(prefix="hopper-cpus-")))
    try:
        target = str(ALLOWED[0])
        extra = write_overrides(g.tmp, {"estimator": {"cpus": target}})
        p = g.start("hopper_control", "estimator", "--params-file", str(default_config()),
                    "--params-file", str(extra))
        _wait_for_log(p, "pinned to CPU")
        assert f"pinned to CPU {target}" in p.stderr()
        threads = len(os.listdir(f"/proc/{p.popen.pid}/task"))
        assert threads > 3  # the interpreter's and the DDS library's threads
        assert _threads_cpus(p.popen.pid) == {target}
    finally:
        g.close()


def test_a_bad_cpus_parameter_names_itself_and_the_allowed_cpus():
    from hopper_bringup.config import default_config

    g = Graph(Path(tempfile.mkdtemp(prefix="hopper-cpus-")))
    try:
        extra = write_overrides(g.tmp, {"controller": {"cpus": "99"}})
        p = g.start("hopper_control", "controller", "--params-file", str(default_config()),
                    "--params-file", str(extra), expect=2)
        assert p.popen.wait(timeout=60) == 2
        assert f"cpus = '99': allowed: CPUs of {cpu_text(ALLOWED)}" in p.stderr()
    finally:
        g.close()


def test_run_refuses_a_bad_cpu_list_before_starting_anything():
    out = run_cli(["run", "--duration", "1", "--cpus", "0-99"], timeout=120)
    assert out.returncode == 2
    assert "--cpus = '0-99': allowed: CPUs of" in out.stderr
    assert "hopper run: plant" not in out.stdout  # nothing was started


def _priorities(specs: list[dict]) -> dict[str, int | None]:
    return {s["name"]: s["parameters"][1].get("rt_priority") for s in specs}


def test_auto_gives_a_realtime_chain_sched_fifo_and_lockstep_none(tmp_path):
    from hopper_bringup.config import default_config
    from hopper_bringup.launcher import RT_PRIORITY, realtime_priority

    rt = tmp_path / "rt.yaml"
    rt.write_text("plant:\n  ros__parameters:\n    timing_mode: realtime\n")
    assert realtime_priority("auto", lockstep=False) == RT_PRIORITY > 0
    assert realtime_priority("auto", lockstep=True) == 0 == realtime_priority("none", False)
    assert _priorities(node_specs(rt, "paper", 1)) == {
        "plant": RT_PRIORITY, "estimator": RT_PRIORITY, "controller": RT_PRIORITY}
    hw = node_specs(default_config(), "paper", 1, plant="hardware", port="/dev/null")
    assert _priorities(hw)["driver"] == RT_PRIORITY
    assert set(_priorities(node_specs(default_config(), "paper", 1)).values()) == {None}
    assert set(_priorities(node_specs(rt, "paper", 1, cpus="none")).values()) == {None}


def _needs_sched_fifo() -> None:
    """Skip where this machine refuses SCHED_FIFO (a node then says so and runs on)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:
        pytest.skip("this machine refuses SCHED_FIFO (the node then says so and runs on)")


def _policies(pid: int) -> dict[str, set[int]]:
    """Scheduling policies of the process's threads, by thread name."""
    out: dict[str, set[int]] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
        out.setdefault(name, set()).add(os.sched_getscheduler(int(tid)))
    return out


def test_a_nodes_rt_priority_puts_its_threads_on_sched_fifo_but_the_dds_async_writer():
    from hopper_bringup.config import default_config

    _needs_sched_fifo()
    g = Graph(Path(tempfile.mkdtemp(prefix="hopper-rt-")))
    try:
        extra = write_overrides(g.tmp, {"estimator": {"rt_priority": 7}})
        p = g.start("hopper_control", "estimator", "--params-file", str(default_config()),
                    "--params-file", str(extra))
        _wait_for_log(p, "SCHED_FIFO priority")
        assert "SCHED_FIFO priority 7" in p.stderr()
        policies = _policies(p.popen.pid)
        asyn = {n for n in policies if n.startswith("dds.asyn")}
        assert asyn, f"no Fast DDS asynchronous writer thread among {sorted(policies)}"
        # the one that can spin stays on the normal scheduler, where it starves nothing
        assert all(policies[n] == {os.SCHED_OTHER} for n in asyn), policies
        assert all(v == {os.SCHED_FIFO} for n, v in policies.items() if n not in asyn), policies
        bad = g.start("hopper_control", "controller", "--params-file", str(default_config()),
                      "-p", "rt_priority:=100", expect=2)
        assert bad.popen.wait(timeout=60) == 2
        assert "rt_priority: allowed range is [0, 99]" in bad.stderr()
    finally:
        g.close()


def test_the_driver_timing_line_gives_the_latency_and_the_share_of_late_answers():
    """The line a hardware run ends with, from the driver's last report: the latency
    percentiles as the driver gave them, the late share of the answered commands, the zero
    torques; before any command was answered, no share."""
    from hopper_bringup.launcher import driver_timing

    line = driver_timing({"samples": "9000", "commands_answered": "8000",
                          "commands_later_than_period": "200", "latency_p50_ms": "0.910",
                          "latency_p99_ms": "3.240", "timeouts": "3",
                          "zero_after_failed_read": "1"})
    assert line == ("driver timing: 9000 samples, 8000 commands answered (latency p50 0.910 ms, "
                    "p99 3.240 ms, 2.5 % later than a period), 3 command timeouts (zero "
                    "torque), 1 zero torques after a failed read")
    assert "0 commands answered (latency p50 - ms, p99 - ms, - % later" in driver_timing({})


SPINS = """
import ctypes, os, sys, threading, time
import numpy as np
from hopper_runtime.sched import fifo_process

n, rest = int(sys.argv[1]), float(sys.argv[2])
data = np.random.default_rng(0).random(n)  # drawn first: at SCHED_FIFO runs the spinner only
fifo_process(5, lambda text: print("said:", text, flush=True))

def spinner():  # sorts (in C, without the interpreter's lock: no wait for it), rests, again
    ctypes.CDLL(None).prctl(15, b"spinner", 0, 0, 0)  # PR_SET_NAME: the name /proc gives
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        np.sort(data, kind="heapsort")
        time.sleep(rest)

th = threading.Thread(target=spinner, name="spinner")
th.start()
while th.is_alive():
    time.sleep(0.2)
print("policy", os.sched_getscheduler(0), flush=True)
"""


def _spins(n: int, rest: float) -> tuple[int, str]:
    """SPINS with a sort of ``n`` numbers between rests of ``rest`` s: its exit code and
    output."""
    import subprocess
    import sys

    _needs_sched_fifo()
    res = subprocess.run([sys.executable, "-c", SPINS, str(n), str(rest)], text=True,
                         capture_output=True, timeout=60)
    return res.returncode, res.stdout + res.stderr


@pytest.mark.realtime  # a thread spins at SCHED_FIFO for a second: not beside other tests
def test_a_thread_spinning_at_sched_fifo_puts_its_process_back_on_the_normal_scheduler():
    from hopper_runtime.sched import RT_SPIN_LIMIT

    code, out = _spins(20_000_000, 0.0)  # a sort of 1-2 s, without a pause
    # said, naming the spinning thread first, and the process ran on (not killed at the hard
    # limit), its threads on the normal scheduler
    assert code == 0, out
    assert f"said: a thread ran {RT_SPIN_LIMIT:g} s at SCHED_FIFO without blocking" in out, out
    assert "the busiest first: spinner" in out, out
    assert f"policy {os.SCHED_OTHER}" in out, out


@pytest.mark.realtime
def test_a_sched_fifo_thread_that_blocks_now_and_then_stays_on_sched_fifo():
    code, out = _spins(200_000, 0.001)  # 2 s of work, in sorts of 15-30 ms
    assert code == 0, out
    assert "said:" not in out and f"policy {os.SCHED_FIFO}" in out, out
