"""The main job through real processes: the graph hops and the launcher reports it."""

import os
import signal
import subprocess
import sys
import threading
import warnings
from pathlib import Path

import pytest
from graph_harness import run_cli, unique_domain

from hopper_bringup.launcher import placement

KNOWN_RCLPY_FLAKE = "Unable to convert call argument '0' to Python object"


def _run_graph(duration: float) -> subprocess.CompletedProcess:
    return _run_graph_with([], duration)


def _run_graph_with(extra: list[str], duration: float) -> subprocess.CompletedProcess:
    return run_cli(["run", "--duration", str(duration), "--wall-limit", "300", *extra])


def test_run_hops_through_the_graph_and_stops_cleanly(tmp_path):
    out = _run_graph(4)
    if out.returncode != 0 and KNOWN_RCLPY_FLAKE in out.stderr:
        # Known, not yet understood, intermittent rclpy take_message failure
        # (docs/limitations.md); retried once only for exactly that message, so no other
        # failure is hidden, and said in the run's summary
        warnings.warn(f"demo run: {KNOWN_RCLPY_FLAKE!r}; retrying once", stacklevel=1)
        out = _run_graph(4)
    assert out.returncode == 0, out.stdout + out.stderr
    hops = [ln for ln in out.stdout.splitlines() if ln.startswith("hop ")]
    assert len(hops) >= 6, out.stdout
    # steady hopping around the in-process simulator's operating point (apex about 0.11 m)
    apex = [float(ln.split("apex")[1].split("m")[0]) for ln in hops[-3:]]
    assert all(0.08 < a < 0.14 for a in apex), hops
    assert "summary:" in out.stdout
    # --cpus auto (the default) on a lockstep graph: the chain pinned to one CPU; each node
    # says where it pinned itself in its log (the launcher prints the folder)
    chain, _rest = placement("auto")
    if chain:
        for name in ("plant", "estimator", "controller"):
            assert f"pinned to CPU {chain}" in _logs(out, name), name


def _logs(out: subprocess.CompletedProcess, name: str) -> str:
    return (Path(out.stdout.split("(logs: ")[1].split(")")[0]) / f"{name}.log").read_text()


def test_bad_controller_parameter_fails_with_its_name(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("controller:\n  ros__parameters:\n    taubar: 2.5\n")
    domain = unique_domain()
    try:
        out = subprocess.run(
            [sys.executable, "-m", "hopper_bringup.cli", "run", "--duration", "2", "--params",
             str(cfg), "--domain", str(domain), "--wall-limit", "60"],
            capture_output=True, text=True, timeout=120)
    finally:
        os.unlink(f"/tmp/hopper-domain-{domain}.lock")
    assert out.returncode == 1
    assert "controller" in out.stderr and "taubar = 2.5: allowed range is [0, 1.78)" in out.stderr


def test_run_controller_option_reaches_the_controller():
    """--controller raibert really runs Raibert's step: hopping decays (the paper's finding).

    Composed, as the next test: the option reaches the nodes' specs, from which the separate
    processes' command lines and the composed process's are made alike (launcher.node_specs),
    and a lockstep run gives the same streams either way (test_exact_lockstep_graph)."""
    out = _run_graph_with(["--controller", "raibert", "--compose"], 4)
    assert out.returncode == 0, out.stdout + out.stderr
    hops = [ln for ln in out.stdout.splitlines() if ln.startswith("hop ")]
    apex = [float(ln.split("apex")[1].split("m")[0]) for ln in hops]
    assert len(apex) >= 4 and apex[-1] < 0.6 * apex[0], hops


def test_height_controller_holds_its_target_through_the_graph(tmp_path):
    """--controller height through real processes: the apex settles on target_apex, which the
    law can only do with the apex state (p included) the estimator's events lead to."""
    cfg = tmp_path / "height.yaml"
    cfg.write_text("controller:\n  ros__parameters:\n    target_apex: 0.07\n")
    out = _run_graph_with(["--controller", "height", "--params", str(cfg), "--compose"], 5)
    assert out.returncode == 0, out.stdout + out.stderr
    hops = [ln for ln in out.stdout.splitlines() if ln.startswith("hop ")]
    apex = [float(ln.split("apex")[1].split("m")[0]) for ln in hops]
    assert len(apex) >= 7 and all(abs(a - 0.07) <= 0.005 for a in apex[-4:]), hops


def test_run_record_writes_a_complete_bag(tmp_path):
    """./hopper run --record: the launcher's Ctrl-C path finishes the bag (metadata included)."""
    import yaml

    bag = tmp_path / "rec"
    out = _run_graph_with(["--record", str(bag)], 2)
    assert out.returncode == 0, out.stdout + out.stderr
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts["/hopper/sensors"] >= 2000 and counts["/hopper/hop_summary"] >= 3
    # the plant waited for the recorder, and the chain's first answers for it to listen: the
    # bag starts with the drop (the first sample) on every stream of the chain
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        for topic in ("/hopper/sensors", "/hopper/state", "/hopper/torque_command"):
            first = next(reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages()
                         if c.topic == topic)
            assert (first.header.stamp.sec, first.header.stamp.nanosec) == (0, 0), topic
    # with a recorder, --cpus auto leaves every process where the kernel puts it
    assert not any("pinned to CPU" in _logs(out, n)
                   for n in ("recorder", "plant", "estimator", "controller"))


def test_a_paced_lockstep_run_goes_no_faster_than_its_pace(tmp_path):
    """./hopper run --compose --pace 1 --record: composed, the lockstep graph runs several times
    faster than real time flat out, but at --pace 1 no sample reaches the bag before its time
    on the wall clock from the first (a slower machine is only later), and the run is the same
    hopping run."""
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "paced"
    out = run_cli(["run", "--compose", "--pace", "1", "--duration", "2", "--record", str(bag)])
    assert out.returncode == 0, out.stdout + out.stderr
    with AnyReader([bag]) as reader:
        seen = [(reader.deserialize(raw, c.msgtype).header.stamp, t)
                for c, t, raw in reader.messages() if c.topic == "/hopper/sensors"]
    stamps = [s.sec + s.nanosec * 1e-9 for s, _ in seen]
    received = [(t - seen[0][1]) * 1e-9 for _, t in seen]
    assert stamps[-1] >= 1.99 and len(stamps) >= 1990
    # a sample goes out on the plant's 2 ms tick at the latest; it may reach the recorder a
    # little sooner after it than the first did (0.05 s of slack for that)
    early = max(s - stamps[0] - r for s, r in zip(stamps, received))
    assert early < 0.05, early
    assert "hop   3" in out.stdout, out.stdout


def test_run_refuses_an_option_out_of_its_range_and_starts_nothing():
    cases = [(["--duration", "-1"], "--duration -1.0: allowed range is (0, inf) s"),
             (["--duration", "nan"], "--duration nan: allowed range is (0, inf) s"),
             (["--wall-limit", "0"], "--wall-limit 0.0: allowed range is (0, inf) s"),
             (["--pace", "2000"], "--pace 2000.0: allowed range is [0, 1000] simulated"),
             (["--domain", "233"], "--domain 233: allowed range is [0, 232]")]
    for args, why in cases:
        out = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "run", *args],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        assert f"hopper run: error: {why}" in out.stderr, out.stderr
        assert "hopper run: plant" not in out.stdout  # nothing was started


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signalled_run_stops_its_graph_and_says_what_it_hopped(sig):
    """Ctrl-C (SIGINT) or SIGTERM to ./hopper run alone, mid-run: the nodes are stopped, the
    summary printed, exit 0. Where rclpy's own handler took the signal, it shut the launcher's
    context down under the spin, which raised ExternalShutdownException or, caught between two
    calls, an RCLError: a traceback and exit 1 (under load, about one SIGTERM in two)."""
    from hopper_runtime.dds import local_range

    domain = unique_domain()
    proc = subprocess.Popen(
        [sys.executable, "-m", "hopper_bringup.cli", "run", "--compose", "--pace", "1",
         "--duration", "60", "--domain", str(domain)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=local_range()),
        # SIGINT's default action, as in a terminal (a shell's background job ignores it, and a
        # child inherits that)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    guard = threading.Timer(180, proc.kill)  # the test's own limit, wall clock
    guard.start()
    try:
        lines = []
        for line in proc.stdout:  # a few hops at real-time pace, then the signal
            lines.append(line)
            if line.startswith("hop   3"):
                proc.send_signal(sig)
                break
        out, err = proc.communicate(timeout=120)
    finally:
        guard.cancel()
        os.unlink(f"/tmp/hopper-domain-{domain}.lock")
        if proc.poll() is None:
            proc.kill()
    out = "".join(lines) + out
    assert proc.returncode == 0, (out[-2000:], err[-3000:])
    assert "Traceback" not in err and "hopper run: interrupted" in out, err[-3000:]
    assert "summary: " in out and "hop   3" in out
