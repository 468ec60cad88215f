"""The swap to the hardware driver, end to end: the emulated ODrive on a real pty, the driver
talking to it through pyserial, the same estimator and controller processes as with the
simulator, over real DDS."""

import math
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from graph_harness import EMULATED_BOARD, REALTIME, Graph, LauncherHung, board_stalls, run_cli
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hopper_hw import odrive_ascii as oa
from hopper_msgs.msg import LegSensors, TorqueCommand

# best effort: the driver's reliable writers keep 1 s of history, and a reliable reader in this
# Python test process would fall behind 1 kHz samples and see /diagnostics seconds late
QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.BEST_EFFORT)
pytestmark = REALTIME  # every test here runs the driver on wall-clock time
WATCHDOG = 0.3  # s, the fault tests' device watchdog (see _driver_graph)


def _config() -> str:
    from hopper_bringup.config import default_config

    return str(default_config())


def _emulator(tmp: Path, *flags: str) -> tuple[subprocess.Popen, Path]:
    link = tmp / "odrive"
    log = open(tmp / "emulator.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "hopper_hw.emulator", *EMULATED_BOARD,
                             "--params", _config(), "--link", str(link), *flags], stdout=log,
                            stderr=subprocess.STDOUT)
    end = time.monotonic() + 30
    while not link.exists() and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.05)
    assert link.exists(), (tmp / "emulator.log").read_text()
    return proc, link


def _can_emulator(tmp: Path, *flags: str) -> tuple[subprocess.Popen, dict]:
    """The emulated board on CAN (python-can's udp_multicast, on a multicast group of its
    own so that other runs on this host are not heard): the process and the driver's
    parameters for it."""
    import random

    group = f"239.{random.randint(64, 127)}.{random.randint(0, 255)}.{random.randint(1, 254)}"
    endpoints = tmp / "flat_endpoints.json"
    log = open(tmp / "emulator.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "hopper_hw.emulator", *EMULATED_BOARD,
                             "--params", _config(), "--can-interface", "udp_multicast",
                             "--can-channel", group, "--endpoints", str(endpoints), *flags],
                            stdout=log, stderr=subprocess.STDOUT)
    end = time.monotonic() + 30
    while not endpoints.exists() and time.monotonic() < end and proc.poll() is None:
        time.sleep(0.05)
    assert endpoints.exists(), (tmp / "emulator.log").read_text()
    return proc, {"can_interface": "udp_multicast", "can_channel": group,
                  "endpoints": str(endpoints)}


def _run_flags(board: dict) -> list[str]:
    """``./hopper run``'s options for the driver's parameters ``board``."""
    return [x for k, v in board.items() for x in (f"--{k.replace('_', '-')}", str(v))]


def _ros_params(board: dict) -> list[str]:
    return [x for k, v in board.items() for x in ("-p", f"{k}:={v}")]


def _stop(proc: subprocess.Popen) -> None:
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _driver_graph(g: Graph, board: dict, diags: list) -> dict:
    """Driver, estimator and controller; armed through ~/arm once this test process sees the
    driver's diagnostics (with arm_on_start, the arming was sometimes over before its first
    diagnostics reached this busy reader)."""
    procs = _start_driver_graph(g, board)
    assert g.spin_until(lambda: "disarmed" in _states(diags), timeout=30), \
        (_diag(diags), procs["driver"].stderr()[-3000:])
    _arm(g, diags, procs)
    return procs


def _armed(g: Graph, diags: list) -> tuple[int, dict]:
    """Once the driver says it is armed: where its "armed" state is in :func:`_states`, and its
    report then. A fault test counts from here: on CAN a fresh clone once lost the heartbeat for
    0.35 s three seconds after connecting, disarmed, before the test's fault began (the driver
    reconnected and armed as it should)."""
    assert g.spin_until(lambda: _states(diags)[-1:] == ["armed"], timeout=30), _states(diags)
    return len(_states(diags)) - 1, _diag(diags)


def _arm(g: Graph, diags: list, procs: dict) -> None:
    """~/arm until it succeeds: over a lossy link (--drop) an arm can fail, and before the
    driver has seen the controller's publisher it refuses (each time saying why)."""
    from std_srvs.srv import Trigger

    client = g.rcl().create_client(Trigger, "/driver/arm")
    assert client.wait_for_service(timeout_sec=20)
    answers = []
    for _ in range(10):
        future = client.call_async(Trigger.Request())
        assert g.spin_until(future.done, timeout=20)
        answers.append(future.result())
        if answers[-1].success:
            break
        g.spin_until(lambda: False, timeout=0.5)
    assert answers[-1].success, answers
    assert g.spin_until(lambda: _states(diags)[-1:] == ["armed"], timeout=10), \
        (_diag(diags), procs["driver"].stderr()[-3000:])


@contextmanager
def _fault_graph(tmp: Path, *flags: str, can: bool = False):
    """The emulator (with fault ``flags``; on CAN with ``can``), the driver graph armed, the
    test's readers of the diagnostics and sensors: (graph, board, diags, sensors, procs),
    ``board`` the driver's parameters for the board (its ``port``, or its CAN bus). On exit
    everything stops; the nodes' exit codes are left in ``graph.exit_codes``."""
    if can:
        emu, board = _can_emulator(tmp, *flags)
    else:
        emu, link = _emulator(tmp, *flags)
        board = {"port": str(link)}
    g = Graph(tmp)
    try:
        diags = g.collect(DiagnosticArray, "/diagnostics")
        sensors = g.collect(LegSensors, "/hopper/sensors", QOS)
        yield g, board, diags, sensors, _driver_graph(g, board, diags)
    finally:
        g.exit_codes = g.close()
        _stop(emu)


def _start_driver_graph(g: Graph, board: dict, arm: bool = False) -> dict:
    cfg = _config()
    # a 0.3 s device watchdog: under the whole suite this shared 2-core machine has stalled the
    # driver for about 100 ms, which trips the default 100 ms watchdog before a fault test gets
    # to its fault (the default is what the device and driver unit tests run)
    # the chain at SCHED_FIFO, as ./hopper run --cpus auto starts a hardware graph
    from hopper_bringup.launcher import RT_PRIORITY

    rt = f"rt_priority:={RT_PRIORITY}"
    procs = {"driver": g.start("hopper_hw", "driver", "--params-file", cfg, *_ros_params(board),
                               "-p", f"arm_on_start:={str(arm).lower()}",
                               "-p", f"watchdog_timeout:={WATCHDOG}", "-p", rt)}
    for name in ("estimator", "controller"):
        procs[name] = g.start("hopper_control", name, "--params-file", cfg, "-p", rt)
    return procs


def _diag(diags: list) -> dict:
    for m in reversed(diags):
        for st in m.status:
            if st.name == "hopper/driver":
                return {kv.key: kv.value for kv in st.values}
    return {}


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _reports(diags: list) -> int:
    """How many reports the driver has made (one a second, and one at each change of state)."""
    return sum(1 for m in diags for st in m.status if st.name == "hopper/driver")


def _states(diags: list) -> list[str]:
    out: list[str] = []
    for m in diags:
        for st in m.status:
            if st.name == "hopper/driver":
                s = {kv.key: kv.value for kv in st.values}["state"]
                if not out or out[-1] != s:
                    out.append(s)
    return out


def _run(extra: list[str], duration: float) -> subprocess.CompletedProcess:
    return run_cli(["run", "--duration", str(duration), "--wall-limit", "300", *extra])


def _steady_apex(out: subprocess.CompletedProcess) -> float:
    assert out.returncode == 0, out.stdout + out.stderr
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("summary:")][0]
    return float(line.split("apex")[1].split("m")[0])


def _apexes(out: subprocess.CompletedProcess) -> list[float]:
    """Every hop's apex above l0 [m], from the launcher's hop lines."""
    return [float(ln.split("apex")[1].split("m")[0]) for ln in out.stdout.splitlines()
            if ln.startswith("hop ")]


# s of hopping in a swap run and in its simulator reference: 17 hops, the last 10 steady (the
# simulator's apexes stay within 8 mm of each other from the first hop on)
SWAP_RUN = 8.0
FEW_HOPS = 12  # hops in SWAP_RUN under which the host disturbed a swap run
STARVED_LATENCY = 3e-3  # s: a chain whose median sample -> command latency is three 1 kHz periods


def _starvation(out: subprocess.CompletedProcess, emulator_log: str) -> str | None:
    """How the host starved the realtime chain in a swap run, or None where it did not: the
    driver's median sample -> command latency over STARVED_LATENCY (``./hopper run`` prints the
    driver's timing at the end; quiet runs here answered in 0.9-1.9 ms). The emulated board's
    stalls (turns of its loop more than 10 ms apart) are said beside it: they are the host's
    or the board's own catching up, which a real board does not have."""
    import re

    timing = re.search(r"latency p50 ([0-9.]+) ms", out.stdout)
    if not timing or float(timing.group(1)) * 1e-3 <= STARVED_LATENCY:
        return None
    why = f"the driver's median sample -> command latency {timing.group(1)} ms"
    stalls = board_stalls(emulator_log)
    if stalls:
        why += f"; the board's loop stalled {stalls[0]} times, {stalls[1]} ms in all"
    return why


def _steadiness(apexes: list[float]) -> tuple[float, int]:
    """(median apex of the last 10 hops, how many of them are within 10 mm of it)."""
    last = sorted(apexes[-10:])
    if not last:
        return 0.0, 0
    median = 0.5 * (last[(len(last) - 1) // 2] + last[len(last) // 2])
    return median, sum(abs(a - median) < 0.01 for a in last)


@pytest.fixture(scope="module")
def swap_params(tmp_path_factory) -> tuple[Path, float]:
    """The swap tests' configuration (the default one: the device's 100 ms watchdog, the
    driver's 20 ms command timeout), and the simulator plant's steady apex on it over
    SWAP_RUN (composed: a lockstep run gives the streams of separate processes, in half the
    time)."""
    params = Path(_config())
    return params, _steady_apex(_run(["--params", str(params), "--compose"], SWAP_RUN))


@pytest.mark.parametrize("transport", ["ascii-0.5.6", "ascii-0.6.11", "can-0.6.11"])
def test_the_swap_hops_like_the_simulator(tmp_path, swap_params, transport):
    """./hopper run --plant hardware --arm against the emulated board, on ASCII with each
    firmware and on CANSimple: the default controller hops steadily (8 of the last 10 hops
    within 10 mm of their median), the median apex within 10 % of the simulator plant's
    steady apex over the same SWAP_RUN. The board runs in real time beside the driver, so a loaded
    host moves its physics: beside two busy loops one run's late torques took 11 % off its
    apex. A run off by more than 10 % is retried as a disturbed one, and the last try may be
    off by up to 15 %.

    A run the host starved (:func:`_starvation`, measured in the run itself) says nothing
    about the swap: late torques do negative work and the hops die out. Where every failed try
    was starved, the test is skipped with the figures; a try that failed unstarved is judged
    as it is. A launcher that has not ended by its timeout is retried too, its stacks kept
    and said; the last try's hang fails the test. On this machine in a slow state (median
    latencies 3.6-7.7 ms against 1.6-1.9 ms documented) ASCII runs came 1-44 % short of the
    simulator's apex; at 10.9 ms the hops fell 59 % short, and at 15-21 ms (a higher-priority
    load on both cores, busy half to two thirds of the time) they died out to 0 mm as in a
    loaded CI run. Quiet, on the same machine, a run at 1 ms of every 2 of that load once
    still came within 12 %."""
    params, a_sim = swap_params
    kind, firmware = transport.split("-")
    # CAN gets one try more: its chain (the board's 1 ms cycles over udp_multicast, all in
    # Python) keeps about 1.5 of 2 cores busy, and quiet runs have needed two retries
    # (docs/limitations.md); every try is held to the same bounds
    tries = 4 if kind == "can" else 3
    tried: list[str] = []  # why each failed try failed
    runs: list[subprocess.CompletedProcess] = []
    judged: int | None = None
    first = ""  # the first try's output
    for attempt in range(tries):
        # up to two retries (each said in the run's summary; every run's output is kept in its
        # try folder, the first in the failure message): a host that starves the driver for
        # 50 ms times its write out and it goes safe, as on a real leg (docs/limitations.md;
        # the emulator stalling inside a batch of lines no longer counts as a disarm). A run
        # hops 25 times in 12 s, quiet or beside two busy loops (40-42 times in 20 s);
        # fewer than FEW_HOPS is a run the host disturbed (with 20 s runs, seen in about one
        # whole-suite run in two, on either ASCII case, and passed on the retry)
        (tmp_path / f"try{attempt}").mkdir()
        if kind == "can":
            emu, board = _can_emulator(tmp_path / f"try{attempt}")
            flags = _run_flags(board)
        else:
            emu, link = _emulator(tmp_path / f"try{attempt}", "--firmware", firmware)
            flags = ["--port", str(link)]
        try:
            hw = _run(["--plant", "hardware", *flags, "--arm", "--params", str(params)], SWAP_RUN)
        except LauncherHung as exc:
            if attempt == tries - 1:
                raise
            # seen once in CI (docs/limitations.md), its cause not known: the try says nothing
            # about the swap, and is retried like a disturbed one, loudly, its stacks kept
            log = tmp_path / f"try{attempt}" / "run.log"
            log.write_text(str(exc))
            tried.append(f"try {attempt + 1}: the launcher did not end (stacks: {log})")
            import warnings

            warnings.warn(f"swap run ({transport}), {tried[-1]}; retrying", stacklevel=1)
            continue
        finally:
            _stop(emu)
        (tmp_path / f"try{attempt}" / "run.log").write_text(hw.stdout + hw.stderr)
        runs.append(hw)
        if attempt == 0:
            first = hw.stdout
        # the launcher prints the driver's state every 2 s: disarmed *after* armed is the case
        # (a first "disarmed" only means the arming came after the first print)
        states = [ln.rsplit("driver ", 1)[1] for ln in hw.stdout.splitlines()
                  if ", driver " in ln]
        disarmed = "armed" in states and "disarmed" in states[states.index("armed"):]
        # a fresh-clone run once stayed armed and hopped 12 times, the hops dying out: the host
        # had starved the realtime chain (the same test passed at once after)
        apexes = _apexes(hw)
        few = len(apexes) < FEW_HOPS
        # beside two busy loops a CAN run hopped 40 times with two single hops of 6 and 22 mm
        # among hops of 108-113 mm, the hop after each as high as before: the stalled chain's
        # apex, not the leg's, and a disturbed run like the others
        a_hw, steady = _steadiness(apexes)
        # two realtime graphs at once once starved the chain for seconds: its late torques
        # did negative work and the hopping died out, armed, to a steady 0 mm (a run the host
        # disturbed as the others; a leg that really hops low still fails after the retries)
        low = a_hw < 0.5 * a_sim
        off = abs(a_hw - a_sim) > 0.10 * a_sim
        if not (disarmed or few or steady < 8 or low or off):
            break
        why = ("the driver was disarmed after arming" if disarmed
               else f"{len(apexes)} hops, fewer than {FEW_HOPS}" if few
               else f"{steady} of the last 10 hops within 10 mm of their median"
               if steady < 8 else f"hops of {a_hw:.4f} m, under half the simulator's"
               if low else f"median apex {a_hw:.4f} m, {a_hw / a_sim - 1:+.1%} off the "
               "simulator's")
        starved = _starvation(hw, (tmp_path / f"try{attempt}" / "emulator.log").read_text())
        if starved:
            why += f", with the host starving the chain ({starved})"
        else:
            judged = attempt  # the latest failed try that says something about the swap
        tried.append(f"try {attempt + 1}: {why}")
        if attempt < tries - 1:  # said in the run's summary, so that a retry is never silent
            import warnings

            warnings.warn(f"swap run ({transport}), try {attempt + 1}: {why}; retrying "
                          f"(output: {tmp_path / f'try{attempt}' / 'run.log'})", stacklevel=1)
    else:
        if judged is None:
            pytest.skip(f"swap ({transport}): the host starved the realtime chain in every "
                        f"try, so its hops say nothing about the swap: {'; '.join(tried)}")
        if judged != attempt:  # the last unstarved failure is the one that counts
            hw = runs[judged]
            apexes = _apexes(hw)
            a_hw, steady = _steadiness(apexes)
            attempt = judged
    assert hw.returncode == 0, hw.stdout + hw.stderr
    assert "driver timing: " in hw.stdout, hw.stdout  # what the starvation is measured by
    assert len(apexes) >= FEW_HOPS and steady >= 8, (hw.stdout, first)  # hops, and steadily
    assert abs(a_hw - a_sim) <= 0.15 * a_sim, (a_hw, a_sim)
    emu_log = (tmp_path / f"try{attempt}" / "emulator.log").read_text()
    assert f"(firmware {firmware})" in emu_log, emu_log


def test_unplug_mid_hop_goes_safe_and_reconnects_disarmed(tmp_path):
    with _fault_graph(tmp_path, "--unplug-at", "2", "--replug-after", "2",
                      "--faults-from", "armed") as (
            g, board, diags, sensors, procs):
        assert g.spin_until(lambda: "disconnected" in _states(diags), timeout=30)
        n_before = len(sensors)
        assert g.spin_until(lambda: _states(diags)[-1] == "disarmed", timeout=30), \
            _states(diags)
        # commands keep coming; two reports later it is still disarmed
        n = _reports(diags)
        assert g.spin_until(lambda: _reports(diags) >= n + 2, timeout=30)
        states = _states(diags)
        cut = states.index("disconnected")
        assert "armed" in states[:cut] and states[-1] == "disarmed", states
        assert "armed" not in states[cut:], states  # never armed again by itself
        d = _diag(diags)
        assert int(d["link_lost"]) == 1 and int(d["connects"]) == 2
        # the device's own watchdog idled the motor while the port was gone
        assert "WATCHDOG_TIMER_EXPIRED" in d["device_errors"], d
        assert len(sensors) > n_before + 100  # sampling again after the reconnect
        assert procs["driver"].popen.poll() is None  # no crash
        assert all(s.motor_torque == 0.0 for s in sensors[n_before + 10:])
    assert g.exit_codes["driver#0"] == 0, (tmp_path / "driver-0.log").read_text()


def test_on_can_a_bus_off_goes_safe_and_a_killed_driver_leaves_the_motor_idle(tmp_path):
    """CANSimple: the board off the bus for 2 s mid-hop is a lost link (its heartbeat stops);
    its own watchdog idles the motor meanwhile; the driver reconnects disarmed. Armed again
    and then killed, the board's heartbeat says idle with the watchdog's error within the
    watchdog's timeout."""
    import can

    from hopper_hw import odrive_can as ocan

    with _fault_graph(tmp_path, "--bus-off-at", "2", "--bus-off-for", "2",
                      "--faults-from", "armed", can=True) as (
            g, board, diags, sensors, procs):
        start, base = _armed(g, diags)
        assert g.spin_until(lambda: "disconnected" in _states(diags)[start:], timeout=30), \
            _states(diags)
        assert g.spin_until(lambda: _states(diags)[-1] == "disarmed", timeout=30), \
            _states(diags)
        states = _states(diags)[start:]
        assert "armed" not in states[states.index("disconnected"):], states  # not by itself
        d = _diag(diags)
        assert int(d["link_lost"]) == int(base["link_lost"]) + 1, (base, d)
        assert int(d["connects"]) == int(base["connects"]) + 1, (base, d)
        assert "no heartbeat" in d["last_error"], d
        assert "WATCHDOG_TIMER_EXPIRED" in d["device_errors"], d  # idled while off the bus
        _arm(g, diags, procs)
        bus = can.Bus(interface="udp_multicast", channel=board["can_channel"])
        try:
            g.kill(procs["driver"])
            t_dead = time.monotonic()
            hb = None
            while time.monotonic() - t_dead < WATCHDOG + 5.0:
                msg = bus.recv(0.1)
                if msg is None or msg.is_remote_frame or \
                        ocan.split_id(msg.arbitration_id) != (0, ocan.HEARTBEAT):
                    continue
                hb = ocan.decode_heartbeat(bytes(msg.data))
                if hb.axis_state == oa.AXIS_STATE_IDLE:
                    break
            t_idle = time.monotonic() - t_dead
        finally:
            bus.shutdown()
        assert hb is not None and hb.axis_state == oa.AXIS_STATE_IDLE, hb
        assert hb.active_errors & ocan.ERROR_WATCHDOG_TIMER_EXPIRED, hb
        # the watchdog's timeout, then at most one heartbeat period (100 ms), and this host
        assert t_idle < WATCHDOG + 0.1 + 0.3, t_idle


def test_corrupted_and_lost_replies_are_resynced_and_counted(tmp_path):
    with _fault_graph(tmp_path, "--corrupt", "0.01", "--drop", "0.005") as (
            g, board, diags, sensors, procs):
        assert g.spin_until(lambda: int(_diag(diags).get("bad_replies", 0)) > 0
                            and int(_diag(diags).get("lost_replies", 0)) > 0
                            and len(sensors) > 2000, timeout=60), _diag(diags)
        d = _diag(diags)
        assert int(d["resyncs"]) == int(d["bad_replies"]) + int(d["lost_replies"])
        assert procs["driver"].popen.poll() is None and d["state"] == "armed", d
        # no corrupted or misattributed reading got through: z stays physical and never jumps
        # (axis 0's turns read as axis 1's would put z near 0.2048 m x motor turns; a resync
        # skips a few periods, in which the body moves at most a few cm)
        z = [s.body_height for s in sensors]
        t = [_stamp(s) for s in sensors]
        assert all(0.4 < v < 0.9 for v in z)
        # (this reader is best effort, so it may miss samples too: allow 3 m/s over each gap)
        assert all(abs(z[i + 1] - z[i]) < 0.06 + 3.0 * (t[i + 1] - t[i])
                   for i in range(len(z) - 1))


def test_controller_killed_zero_torque_then_driver_killed_device_watchdog(tmp_path):
    from hopper_hw.motor import ODriveAscii, SerialLink

    with _fault_graph(tmp_path) as (g, board, diags, sensors, procs):
        assert g.spin_until(lambda: any(abs(s.motor_torque) > 0.1 for s in sensors[-500:]),
                            timeout=30), "not hopping"
        d = _diag(diags)
        assert d["state"] == "armed" and d["device_errors"] == "none", d
        g.kill(procs["controller"])
        t_kill = time.time()
        assert g.spin_until(lambda: int(_diag(diags).get("timeouts", 0)) >= 1, timeout=5)

        def after() -> list:
            return [s for s in sensors if _stamp(s) > t_kill]

        # the timing is judged from the driver's stamps; this reader may receive the samples
        # later than the (reliable, low-rate) diagnostics, so wait until they are here
        assert g.spin_until(lambda: any(s.motor_torque == 0.0 for s in after()), timeout=5)
        t_zero = _stamp(next(s for s in after() if s.motor_torque == 0.0))
        assert g.spin_until(lambda: _stamp(sensors[-1]) > t_zero + 0.3, timeout=5)
        # the host timeout (20 ms) plus the stalls of this shared machine: up to ~0.1 s seen on
        # a quiet host, 0.21 s in a fresh clone's suite while the host starved the VM (a loop of
        # 1.2 s of CPU took 3.2 s). The bound stays under the device's watchdog (WATCHDOG), which
        # is what would end the torque of a driver without the timeout
        assert t_zero - t_kill < 0.25, t_zero - t_kill
        assert all(s.motor_torque == 0.0 for s in after() if _stamp(s) > t_zero)
        g.kill(procs["driver"])  # the driver dies too: nobody feeds the device's watchdog
        t_dead = time.monotonic()
        dev = ODriveAscii(SerialLink(board["port"], timeout=0.2))
        dev.open()
        try:  # reads do not feed the watchdog: poll until the device says it expired
            st = dev.status()
            while st.armed and time.monotonic() - t_dead < WATCHDOG + 10.0:
                time.sleep(0.05)
                st = dev.status()
        finally:
            dev.close()
        assert not st.armed and st.errors.get("axis0.error") == 0x800, st


def test_a_second_publisher_of_torque_commands_disarms_and_nothing_it_sends_is_applied(
        tmp_path):
    """Only the controller commands the motor: another node that publishes the command topic
    (here this test's, with garbage and a torque the controller never sends) disarms the
    driver at once, and none of its commands reaches the motor."""
    from hopper_msgs.msg import AppliedTorque

    with _fault_graph(tmp_path) as (g, board, diags, sensors, procs):
        applied = g.collect(AppliedTorque, "/hopper/applied_torque", QOS)
        assert g.spin_until(lambda: any(abs(s.motor_torque) > 0.1 for s in sensors[-500:]),
                            timeout=30), "not hopping"
        assert int(_diag(diags)["foreign_publishers"]) == 0
        pub = g.rcl().create_publisher(TorqueCommand, "/hopper/torque_command", 10)
        t_pub = time.time()
        values = (0.777, math.nan, math.inf, 1e9, -0.777)
        end = time.monotonic() + 3.0
        k = 0
        while time.monotonic() < end:  # a fresh stamp each time: only the publisher is wrong
            cmd = TorqueCommand(torque=values[k % len(values)])
            cmd.header.stamp = sensors[-1].header.stamp
            pub.publish(cmd)
            k += 1
            g.spin_until(lambda: False, timeout=0.005)
        assert g.spin_until(lambda: _diag(diags).get("state") == "disarmed", timeout=10), \
            _states(diags)
        d = _diag(diags)
        assert int(d["foreign_publishers"]) == 1 and int(d["refused_publishers"]) > 0, d
        # nothing of the intruder's was applied, nor garbage sent to the board
        assert d["device_errors"] == "none", d
        assert not any(abs(abs(a.torque) - 0.777) < 1e-6 for a in applied)
        assert not any(abs(abs(s.motor_torque) - 0.777) < 1e-6 for s in sensors)
        late = [s for s in sensors if _stamp(s) > t_pub + 0.2]
        assert late and all(s.motor_torque == 0.0 for s in late)
        # asked to arm while the intruder is there: refused, saying why
        from std_srvs.srv import Trigger

        client = g.rcl().create_client(Trigger, "/driver/arm")
        future = client.call_async(Trigger.Request())
        assert g.spin_until(future.done, timeout=20)
        answer = future.result()
        assert not answer.success and f"{g.rcl().get_fully_qualified_name()} publishes" in \
            answer.message, answer.message
    assert g.exit_codes["driver#0"] == 0, (tmp_path / "driver-0.log").read_text()


def test_the_same_estimator_and_controller_for_both_plants(tmp_path):
    import yaml

    from hopper_bringup.launcher import node_commands

    runs = {}
    for plant in ("sim", "hardware"):
        (tmp_path / plant).mkdir()
        cmds = dict(node_commands(Path(_config()), "paper", 1, tmp_path / plant, plant=plant,
                                  port="/dev/ttyACM0", arm=True))
        overrides = yaml.safe_load((tmp_path / plant / "overrides.yaml").read_text())
        runs[plant] = (cmds, overrides)
    (sim, o_sim), (hw, o_hw) = runs["sim"], runs["hardware"]
    assert set(sim) == {"plant", "estimator", "controller"}
    assert set(hw) == {"driver", "estimator", "controller"}
    def _unplaced(o: dict | None) -> dict:  # overrides but the CPU placement and priority
        return {k: v for k, v in ((o or {}).get("ros__parameters") or {}).items()
                if k not in ("cpus", "rt_priority")}

    for name in ("estimator", "controller"):
        assert sim[name][:-1] == hw[name][:-1]  # same executable, same configuration file
        assert _unplaced(o_sim.get(name)) == _unplaced(o_hw.get(name))  # and the same overrides
    # --cpus auto pins the lockstep simulation's chain, and leaves a realtime driver's where
    # the kernel puts it, at SCHED_FIFO
    from hopper_bringup.launcher import RT_PRIORITY

    assert o_hw["driver"]["ros__parameters"] == {"arm_on_start": True, "port": "/dev/ttyACM0",
                                                 "rt_priority": RT_PRIORITY}
    assert all("cpus" not in (o_hw.get(n) or {}).get("ros__parameters", {}) for n in hw)
