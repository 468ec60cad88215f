"""A lockstep run is the same on a busy machine, with its nodes stopped and continued, as on a
quiet one: every field of every sensor sample, state and torque command, read from the bags."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from graph_harness import Graph, made_once, unique_domain

DURATION, SEED = 8.0, 3


def _children(pid: int) -> dict[str, int]:
    """The launcher's node processes by executable name (from /proc; a node is its script run
    by the venv's Python)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmd = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            for arg in cmd[:2]:
                out[Path(arg.decode()).name] = int(entry.name)
    return out


def _busy_loops(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _record(tmp: Path, name: str, disturb: bool = False, compose: bool = False) -> Path:
    """``./hopper run --duration 8 --seed 3 --record``; with ``disturb``: two busy loops per
    core beside it, the controller stopped for 2 s in a stance, the estimator for 1 s later;
    with ``compose``: ``--compose``."""
    from hopper_msgs.msg import PhaseEvent

    bag = tmp / name
    domain = unique_domain()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    loads = _busy_loops(2 * os.cpu_count()) if disturb else []
    run = subprocess.Popen([sys.executable, "-m", "hopper_bringup.cli", "run", "--duration",
                            str(DURATION), "--seed", str(SEED), "--record", str(bag),
                            "--domain", str(domain), *(["--compose"] if compose else [])],
                           env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    g = Graph(tmp, domain=domain)
    try:
        if disturb:
            events = g.collect(PhaseEvent, "/hopper/events")
            stance = [PhaseEvent.TOUCHDOWN]
            for hop, node, seconds in ((3, "controller", 2.0), (6, "estimator", 1.0)):
                assert g.spin_until(lambda hop=hop: any(
                    e.event in stance and e.hop >= hop for e in events), timeout=120), run.pid
                pid = _children(run.pid)[node]
                os.kill(pid, signal.SIGSTOP)  # a few ms into the stance of this hop
                time.sleep(seconds)
                os.kill(pid, signal.SIGCONT)
        out, _ = run.communicate(timeout=400)
    finally:
        if run.poll() is None:
            run.kill()
        for p in loads:
            p.kill()
            p.wait()
        g.close()
    assert run.returncode == 0, out
    return bag


def _streams(bag: Path) -> dict[str, list[tuple]]:
    """Every field of every message of the three lockstep streams, in recorded order."""
    from rosbags.highlevel import AnyReader

    topics = ("/hopper/sensors", "/hopper/state", "/hopper/torque_command")
    out: dict[str, list[tuple]] = {t: [] for t in topics}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            fields = [f for f in msg.__dataclass_fields__ if f not in ("header", "__msgtype__")]
            out[conn.topic].append((msg.header.stamp.sec, msg.header.stamp.nanosec,
                                    msg.header.frame_id, *(getattr(msg, f) for f in fields)))
    return out


@pytest.fixture(scope="module")
def quiet(tmp_path_factory):
    """The reference: separate processes on a quiet machine."""
    # made once for the run (the tests only read it)
    streams = _streams(made_once(tmp_path_factory, "lockstep", lambda d: _record(d, "quiet"))
                       / "quiet")
    n = int(round(DURATION * 1000))
    for topic, rows in streams.items():  # one message per sample from the drop to the end
        assert n - 2 <= len(rows) <= n, (topic, len(rows))
    # the run hopped: the torque commands include the stance push
    assert max(r[3] for r in streams["/hopper/torque_command"]) > 1.0
    return streams


def _assert_same(a: dict, b: dict) -> None:
    for topic, rows in a.items():
        assert len(b[topic]) == len(rows), (topic, len(b[topic]), len(rows))
        first = next(i for i, (x, y) in enumerate(zip(rows, b[topic])) if x != y) \
            if rows != b[topic] else None
        assert first is None, (topic, first, rows[first], b[topic][first])


def test_a_lockstep_run_is_identical_under_load_and_with_nodes_stopped(quiet, tmp_path):
    _assert_same(quiet, _streams(_record(tmp_path, "busy", disturb=True)))


def test_a_composed_run_gives_the_streams_of_separate_processes(quiet, tmp_path):
    _assert_same(quiet, _streams(_record(tmp_path, "composed", compose=True)))
