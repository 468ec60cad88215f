"""The graph through the ROS 2 command line tools as a ROS user drives it: ``ros2 run``,
``ros2 launch``, ``ros2 node/topic/param/service/interface/pkg``. Real processes throughout.
Skipped where no ``ros2`` is installed (``./hopper test`` installs it when HOPPER_ROS2_TOOLS
names a directory with the tools' ``install.sh``)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from graph_harness import EMULATED_BOARD, REALTIME, Graph, ros2_tools
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hopper_msgs.msg import HopSummary, LegSensors

pytestmark = pytest.mark.ros2_tools


@pytest.fixture(autouse=True, scope="module")
def _the_tools():
    if not ros2_tools():
        pytest.skip("no ros2 command line tools (set HOPPER_ROS2_TOOLS to the directory of "
                    "their install.sh, or source a ROS 2 Jazzy install)")


ROOT = Path(__file__).resolve().parents[1]
LATCHED = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _config() -> str:
    from hopper_bringup.config import default_config

    return str(default_config())


class Tools:
    """``ros2 ...`` on the graph's domain; long-running ones (run, launch) in process groups
    of their own, stopped with SIGINT as a user's Ctrl-C stops them."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph
        self.env = dict(graph.env)
        self.running: list[tuple[str, subprocess.Popen, Path]] = []

    def __call__(self, *args: str, timeout: float = 60.0, check: bool = True
                 ) -> subprocess.CompletedProcess:
        out = subprocess.run(["ros2", *args], env=self.env, capture_output=True, text=True,
                             timeout=timeout)
        if check:
            assert out.returncode == 0, f"ros2 {' '.join(args)}: {out.stdout}{out.stderr}"
        return out

    def start(self, *args: str) -> subprocess.Popen:
        log = self.graph.tmp / f"ros2-{len(self.running)}.log"
        proc = subprocess.Popen(["ros2", *args], env=self.env, stdout=open(log, "wb"),
                                stderr=subprocess.STDOUT, start_new_session=True)
        self.running.append((" ".join(args), proc, log))
        return proc

    def stop(self, proc: subprocess.Popen, timeout: float = 20.0) -> int:
        if proc.poll() is None:  # Ctrl-C: the terminal signals the whole process group
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        return proc.returncode

    def log(self, proc: subprocess.Popen) -> str:
        return next(p.read_text(errors="replace") for _a, q, p in self.running if q is proc)

    def close(self) -> dict[str, int]:
        codes = {a: self.stop(p) for a, p, _log in self.running}
        self("daemon", "stop", check=False)  # the CLI's daemon for this domain
        for _a, p, _log in self.running:  # nothing of a group outlives the test
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        return codes

    def poll(self, *args: str, until, timeout: float = 60.0) -> subprocess.CompletedProcess:
        """``ros2 ARGS`` run again every 0.5 s until ``until(result)`` holds or ``timeout`` has
        passed; the last result. The CLI's view of the graph lags the graph: its daemon, or
        the graph of its own it falls back to, discovers nodes and endpoints a little late."""
        end = time.monotonic() + timeout
        while True:
            got = self(*args, check=False)
            if until(got) or time.monotonic() >= end:
                return got
            time.sleep(0.5)

    def param(self, node: str, name: str, timeout: float = 60.0) -> str:
        """``ros2 param get NODE NAME``'s value, asked again while the CLI says "Node not
        found" (seen just after ``ros2 node list`` had it, on a loaded host)."""
        got = self.poll("param", "get", node, name, timeout=timeout,
                        until=lambda r: r.returncode == 0
                        or "Node not found" not in r.stdout + r.stderr)
        assert got.returncode == 0, f"ros2 param get {node} {name}: {got.stdout}{got.stderr}"
        out = got.stdout.strip()
        return out.split(" is: ", 1)[1] if " is: " in out else out

    def wait_output(self, *args: str, has: set[str], timeout: float = 60.0) -> str:
        """The output of ``ros2 ARGS`` once every line of ``has`` is among its lines (or the
        timeout has passed): a node the CLI lists may not have had its endpoints discovered
        yet, so what it publishes and takes shows a little later."""
        return self.poll(*args, timeout=timeout, until=lambda r: has <= {
            ln.strip() for ln in r.stdout.splitlines()}).stdout

    def wait_nodes(self, names: set[str], timeout: float = 60.0) -> set[str]:
        return set(self.wait_output("node", "list", has=names, timeout=timeout).split())


@pytest.fixture
def tools(graph):
    t = Tools(graph)
    yield t
    t.codes = t.close()


def _hops(graph: Graph, hops: list, n: int, timeout: float) -> bool:
    return graph.spin_until(lambda: len(hops) >= n, timeout)


def test_ros2_run_every_node_then_topics_params_and_services(graph, tools, tmp_path):
    cfg = _config()
    bag = tmp_path / "bag"
    runs = {
        # in lockstep, as the configuration has it: a gain set while hopping then shows in
        # the next five hops (in realtime a late period upset a hop, and the climb took longer)
        "plant": tools.start("run", "hopper_sim", "plant", "--ros-args", "--params-file", cfg),
        "estimator": tools.start("run", "hopper_control", "estimator", "--ros-args",
                                 "--params-file", cfg),
        "controller": tools.start("run", "hopper_control", "controller", "--ros-args",
                                  "--params-file", cfg),
        "recorder": tools.start("run", "hopper_bag", "recorder", "--ros-args",
                                "--params-file", cfg, "-p", f"output:={bag}"),
        "view": tools.start("run", "hopper_bag", "view", "--ros-args", "-p", "port:=0"),
    }
    seen = tools.wait_nodes({f"/{n}" for n in runs})
    assert {f"/{n}" for n in runs} <= seen, seen
    wanted = {f"{topic} [{kind}]" for topic, kind in [
        ("/hopper/sensors", "hopper_msgs/msg/LegSensors"),
        ("/hopper/torque_command", "hopper_msgs/msg/TorqueCommand"),
        ("/hopper/state", "hopper_msgs/msg/HopperState"),
        ("/hopper/markers", "visualization_msgs/msg/MarkerArray")]}
    topics = tools.wait_output("topic", "list", "-t", has=wanted)
    assert wanted <= set(topics.splitlines()), topics
    # `ros2 topic hz` sees the sensor stream (it runs until stopped, as Ctrl-C stops it; the
    # rate it prints is the wall-clock rate at which it kept up, so only its presence is checked)
    hz_proc = tools.start("topic", "hz", "/hopper/sensors", "--window", "1000")
    end = time.monotonic() + 60
    while "average rate:" not in tools.log(hz_proc) and time.monotonic() < end:
        time.sleep(0.1)
    tools.stop(hz_proc)
    rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", tools.log(hz_proc))]
    assert rates and rates[-1] > 50, tools.log(hz_proc)
    # the next hop with `ros2 topic echo --once` and a volatile reader (a plain one gets the
    # latched history first, oldest first: docs/limitations.md)
    hops = graph.collect(HopSummary, "/hopper/hop_summary", LATCHED)
    assert _hops(graph, hops, 3, 30), "no hopping"
    graph.drain()  # what came while the CLI ran: the newest hop is the live one
    newest = hops[-1].hop
    echoed = yaml.safe_load(tools("topic", "echo", "/hopper/hop_summary", "--once",
                                  "--qos-durability", "volatile", "--qos-reliability",
                                  "reliable", timeout=30).stdout.split("---")[0])
    assert echoed["hop"] > newest, (echoed["hop"], [h.hop for h in hops])
    # a gain set while hopping takes: a larger stance torque, a higher hop
    assert float(tools.param("/controller", "taubar")) == pytest.approx(1.2)
    graph.drain()
    before = sum(h.apex_height for h in hops[-2:]) / 2
    assert "Set parameter successful" in tools("param", "set", "/controller", "taubar",
                                               "1.6").stdout
    graph.drain()  # the hops that ended while the CLI ran
    assert _hops(graph, hops, len(hops) + 5, 30)
    after = sum(h.apex_height for h in hops[-2:]) / 2
    assert after > before + 0.02, (before, after, [(h.hop, h.apex_height) for h in hops[-8:]])
    # a value out of its range is refused by name, and changes nothing
    out = tools("param", "set", "/controller", "taubar", "99.0", check=False)
    refused = out.stdout + out.stderr
    assert "Setting parameter failed" in refused and "taubar" in refused, refused
    assert float(tools.param("/controller", "taubar")) == pytest.approx(1.6)
    # pause: the sample time stands still; unpause: it runs on; reset: it starts again
    sensors = graph.collect(LegSensors, "/hopper/sensors")
    diags = graph.collect(DiagnosticArray, "/diagnostics")
    out = tools("service", "call", "/plant/pause", "std_srvs/srv/SetBool", "{data: true}").stdout
    assert "success=True" in out, out
    paused_at = float(re.search(r"paused at t = ([0-9.]+) s", out).group(1))

    def stamp_of(m) -> float:
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

    assert graph.spin_until(lambda: sensors and stamp_of(sensors[-1]) >= paused_at - 1e-6, 20)
    stamp, count = stamp_of(sensors[-1]), len(sensors)
    reports = len(diags)  # the plant's next report (1 Hz) and the samples until then
    assert graph.spin_until(lambda: len(diags) >= reports + 2, 20)
    assert len(sensors) == count and stamp == pytest.approx(paused_at, abs=1e-6), \
        "a paused plant kept publishing"
    tools("service", "call", "/plant/pause", "std_srvs/srv/SetBool", "{data: false}")
    assert graph.spin_until(lambda: len(sensors) > count + 200, 20)
    assert "success=True" in tools("service", "call", "/plant/reset",
                                   "std_srvs/srv/Trigger").stdout
    assert graph.spin_until(lambda: sensors[-1].header.stamp.sec < stamp - 1.0, 20), \
        "the sample time did not start again"
    for name, proc in runs.items():
        assert tools.stop(proc) == 0, f"ros2 run {name}: {tools.log(proc)[-2000:]}"
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/hopper/sensors"] > 2000 and counts["/hopper/markers"] > 30, counts


def test_ros2_launch_arguments_reach_their_nodes(graph, tools, tmp_path):
    mine = tmp_path / "mine.yaml"
    doc = yaml.safe_load(Path(_config()).read_text())
    doc["controller"]["ros__parameters"]["kp"] = 95.0
    mine.write_text(yaml.safe_dump(doc))
    launch = tools.start("launch", "hopper_bringup", "hopper.launch.py", "controller:=raibert",
                         "seed:=3", "duration:=2.5", f"params:={mine}")
    assert {"/plant", "/estimator", "/controller"} <= tools.wait_nodes(
        {"/plant", "/estimator", "/controller"}), tools.log(launch)
    assert tools.param("/controller", "law") == "raibert"
    assert tools.param("/plant", "seed") == "3"
    assert float(tools.param("/plant", "run_until")) == 2.5
    assert float(tools.param("/controller", "kp")) == 95.0  # the params file's own value
    # the plant holds still after the duration: its reports say 2.5 s of sample time, and
    # keep saying it (read on its 1 Hz /diagnostics: a lockstep run may be over before this
    # process's reader of the 1 kHz stream is matched)
    diags = graph.collect(DiagnosticArray, "/diagnostics")

    def sim_times() -> list[str]:
        return [kv.value for d in diags for st in d.status if st.name == "hopper/plant"
                for kv in st.values if kv.key == "sim_time"]

    assert graph.spin_until(lambda: "2.500000" in sim_times(), 60), sim_times()
    n = len(sim_times())
    assert graph.spin_until(lambda: len(sim_times()) >= n + 2, 10)
    assert set(sim_times()[n - 1:]) == {"2.500000"}, sim_times()
    assert tools.stop(launch) == 0, tools.log(launch)[-3000:]


@REALTIME
def test_ros2_launch_the_hardware_driver_against_the_emulated_board(graph, tools, tmp_path):
    link = tmp_path / "odrive"
    emu = tools.start("run", "hopper_hw", "emulator", *EMULATED_BOARD, "--params", _config(),
                      "--link", str(link))
    try:
        end = time.monotonic() + 30
        while not link.exists() and time.monotonic() < end:
            time.sleep(0.1)
        assert link.exists(), tools.log(emu)
        hops = graph.collect(HopSummary, "/hopper/hop_summary", LATCHED)
        launch = tools.start("launch", "hopper_bringup", "hopper.launch.py", "plant:=hardware",
                             f"port:={link}", "arm:=true")
        assert "/driver" in tools.wait_nodes({"/driver"}), tools.log(launch)
        assert tools.param("/driver", "port") == str(link)
        assert tools.param("/driver", "arm_on_start") == "True"
        assert _hops(graph, hops, 3, 60), tools.log(launch)[-3000:]
        assert tools.stop(launch) == 0, tools.log(launch)[-3000:]
    finally:
        assert tools.stop(emu) == 0, tools.log(emu)
    assert not link.exists()  # the emulator removes its link as it exits


def test_ros2_launch_composed(graph, tools):
    launch = tools.start("launch", "hopper_bringup", "hopper.launch.py", "compose:=true",
                         "duration:=1.5", "seed:=4")
    names = {"/plant", "/estimator", "/controller"}
    assert names <= tools.wait_nodes(names), tools.log(launch)
    assert tools.param("/plant", "seed") == "4"
    takes = "/hopper/sensors: hopper_msgs/msg/LegSensors"
    info = tools.wait_output("node", "info", "/estimator", has={takes})
    assert takes in info, info
    assert tools.stop(launch) == 0, tools.log(launch)[-3000:]
    assert "graph" in tools.log(launch)  # one process: ros2 run hopper_bringup graph


@pytest.mark.parametrize("args, says", [
    (["controller:=bogus"], "controller = 'bogus': allowed: paper, raibert, height"),
    (["plant:=real"], "plant = 'real': allowed: sim, hardware"),
    (["seed:=abc"], "seed:='abc': an integer"),
    (["arm:=yes"], "arm:='yes': true or false"),
    (["params:=/nonexistent.yaml"], "no such file"),
    (["duration:=-5"], "duration = -5.0: allowed range is [0, inf) s"),
    (["pace:=-1"], "pace = -1.0: allowed range is [0, 1000] simulated seconds per wall second"),
])
def test_a_bad_launch_argument_is_refused_with_what_is_allowed(tools, args, says):
    out = tools("launch", "hopper_bringup", "hopper.launch.py", *args, timeout=60, check=False)
    assert out.returncode != 0
    assert says in out.stdout + out.stderr, out.stdout + out.stderr


def test_the_workspace_setup_alone_serves_ros2_interface_and_pkg():
    """An environment hook of hopper_msgs puts the wheels' prefix on AMENT_PREFIX_PATH: after
    `source install/setup.bash` in the venv, nothing else is needed."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("AMENT_", "COLCON_"))}
    script = (f"source {ROOT}/install/setup.bash && ros2 interface show "
              "hopper_msgs/msg/LegSensors && echo ==== && ros2 pkg list")
    out = subprocess.run(["bash", "-c", script], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    shown, pkgs = out.stdout.split("====")
    assert "builtin_interfaces/Time stamp" in shown  # std_msgs/Header expanded: std_msgs found
    assert {"hopper_msgs", "hopper_sim", "std_msgs", "rclpy"} <= set(pkgs.split())
