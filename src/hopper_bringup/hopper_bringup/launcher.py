"""``./hopper run``: the whole graph as separate processes, one YAML, live per-hop lines."""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NODES = [("hopper_sim", "plant"), ("hopper_control", "estimator"),
         ("hopper_control", "controller")]
PLANTS = {"sim": ("hopper_sim", "plant"), "hardware": ("hopper_hw", "driver")}
RT_PRIORITY = 10  # SCHED_FIFO priority of a realtime graph's control chain (--cpus auto)
# the largest ROS_DOMAIN_ID: DDS puts a domain's ports at 7400 + 250 x domain and up, past
# 65535 above it
MAX_DOMAIN = 232
PACE = (0.0, 1000.0)  # the plant's lockstep_pace range (hopper_sim.plant_core)
PACE_TEXT = "simulated seconds per wall second (0: as fast as the chain answers)"


def placement(cpus: str = "auto", lockstep: bool = True,
              recording: bool = False) -> tuple[str, str]:
    """``--cpus``: the ``cpus`` parameter of the control chain (plant or driver, estimator,
    controller), and the CPUs of the launcher itself; '' leaves a process where the kernel
    puts it (and a ``cpus`` in the YAML applies). The recorder is never pinned.

    - ``auto``: for a lockstep simulation on a machine with two or more CPUs, the chain on the
      last CPU and the launcher on the others. A lockstep step is a chain of three messages,
      each waking the next node; on the same CPU that wake-up is much cheaper than across
      CPUs (on the Intel machine of bench/RESULTS.md the lockstep graph ran 1.2-1.6x faster so;
      on its AMD machines the kernel's placement was faster in every run, 1.1-1.7x: there
      ``--cpus none`` is the faster choice, a rule by vendor would rest on three machines, and
      measuring both at each start would cost seconds and be noisy). No pinning in
      realtime (``timing_mode: realtime``, or the hardware driver): on one CPU the sample ->
      command latency was lower (p50 0.41 against 0.55 ms) but 1 kHz periods were taken late
      more often (189-420 against 101-147 in 21 s). None with a recorder either: it paces a
      lockstep graph, and with the chain pinned its 20 s runs went 1.26-1.36x real time
      against 1.37-1.50x where the kernel put everything.
    - ``none``: no pinning.
    - a CPU list (``taskset -c`` form: '1', '0,2', '0-3'): the chain there, the rest unpinned.
    """
    import os

    from hopper_runtime.sched import cpu_text, parse_cpus

    if cpus == "none":
        return "", ""
    if cpus == "auto":
        allowed = sorted(os.sched_getaffinity(0))
        if len(allowed) < 2 or not lockstep or recording:
            return "", ""
        return str(allowed[-1]), cpu_text(allowed[:-1])
    return cpu_text(parse_cpus(cpus, "--cpus") or ()), ""


def realtime_priority(cpus: str = "auto", lockstep: bool = True) -> int:
    """``--cpus auto``: the SCHED_FIFO priority of a realtime graph's control chain (plant or
    driver, estimator, controller; 0 for lockstep, where a chain that runs flat out must not
    shut out the rest of the machine). At 1 kHz on this 2-core machine it took periods late
    about a third as often (0.18 % against 0.66 % in 60 s, bench/bench_graph.py). Never
    together with pinning: with every node and its DDS threads at one FIFO priority on one CPU
    the graph did not start in the bench (FIFO threads of equal priority do not share a CPU)."""
    return RT_PRIORITY if cpus == "auto" and not lockstep else 0


def runs_lockstep(params_file: str | Path, plant: str = "sim") -> bool:
    """Whether this graph steps in lockstep: the simulator with its ``timing_mode`` (the
    plant's section of the YAML, else the wildcard one; default lockstep)."""
    if plant != "sim":
        return False
    import yaml

    doc = yaml.safe_load(Path(params_file).read_text()) or {}
    for section in ("plant", "/plant", "/**"):
        mode = ((doc.get(section) or {}).get("ros__parameters") or {}).get("timing_mode")
        if mode is not None:
            return mode == "lockstep"
    return True


def executable(pkg: str, exe: str) -> Path:
    """Where ``ros2 run pkg exe`` looks."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(pkg)) / "lib" / pkg / exe


def node_specs(params_file: str | Path, controller: str, seed: int,
               record: str | Path | None = None, duration: float = 0.0, plant: str = "sim",
               port: str | None = None, arm: bool = False, cpus: str = "auto",
               view: int | None = None, hardware: dict | None = None,
               pace: float = 0.0) -> list[dict]:
    """The graph: package, executable, node name and parameters (files and overrides) of every
    node. ``./hopper run`` and ``launch/hopper.launch.py`` both build from this. With
    ``plant="hardware"`` the hardware driver takes the simulator's place; the estimator and the
    controller are the same nodes with the same parameters. ``cpus``: see :func:`placement`.
    ``view``: a port for the Foxglove live view (``ros2 run hopper_bag view``; 0: a free one),
    or None for no view. ``pace``: a lockstep plant's ``lockstep_pace`` (0: as fast as the
    chain answers)."""
    from hopper_control.laws import LAWS

    if controller not in LAWS:
        raise ValueError(f"controller = {controller!r}: allowed: {', '.join(LAWS)}")
    if plant not in PLANTS:
        raise ValueError(f"plant = {plant!r}: allowed: {', '.join(PLANTS)}")
    if not 0.0 <= duration < math.inf:
        raise ValueError(f"duration = {duration}: allowed range is [0, inf) s (0: runs on)")
    if not PACE[0] <= pace <= PACE[1]:
        raise ValueError(f"pace = {pace}: allowed range is [{PACE[0]:g}, {PACE[1]:g}] "
                         f"{PACE_TEXT}")
    lockstep = runs_lockstep(params_file, plant)
    chain_cpus, _other = placement(cpus, lockstep, bool(record))
    rt = realtime_priority(cpus, lockstep)
    specs = []
    if record:  # first, so that it listens before the plant takes its first step
        specs.append({"package": "hopper_bag", "executable": "recorder", "name": "recorder",
                      "parameters": [str(params_file), {"output": str(record)}]})
    for pkg, exe in [PLANTS[plant], *NODES[1:]]:
        overrides: dict = {"cpus": chain_cpus} if chain_cpus else {}
        if rt:
            overrides["rt_priority"] = rt
        if exe == "driver":
            overrides["arm_on_start"] = bool(arm)
            if record:  # the bag holds the run from the controller's first command
                overrides["wait_for_recorder"] = True
            if port:
                overrides["port"] = str(port)
            overrides.update(hardware or {})  # the CAN transport's parameters
        if exe == "plant":
            overrides["seed"] = seed
            if duration > 0:
                overrides["run_until"] = float(duration)
            if pace > 0:
                overrides["lockstep_pace"] = float(pace)
            if record:
                overrides["wait_for_subscribers"] = 2  # estimator and recorder
                overrides["wait_for_recorder"] = True
        if exe == "controller":
            overrides["law"] = controller
        if exe in ("estimator", "controller") and record and lockstep:
            # the next node and the recorder (a lockstep plant sends the sample again; in
            # realtime an unanswered sample would be a period without control)
            overrides["wait_for_subscribers"] = 2
        specs.append({"package": pkg, "executable": exe, "name": exe,
                      "parameters": [str(params_file), overrides]})
    if view is not None:  # off the control chain: never pinned with it
        if not 0 <= int(view) <= 65535:
            raise ValueError(f"view = {view}: a port, 0 to 65535")
        specs.append({"package": "hopper_bag", "executable": "view", "name": "view",
                      "parameters": [str(params_file), {"port": int(view)}]})
    return specs


def write_overrides(directory: Path, overrides: dict[str, dict]) -> Path:
    """A parameter file with per-node overrides. (A ``-p name:=value`` after ``--params-file``
    does not override a value that the file sets for that node; a second file does.)"""
    import yaml

    class Plain(yaml.SafeDumper):  # rcl's parameter parser reads no YAML anchors (&id001)
        def ignore_aliases(self, data) -> bool:
            return True

    path = Path(directory) / "overrides.yaml"
    path.write_text(yaml.dump({node: {"ros__parameters": values}
                               for node, values in overrides.items() if values}, Dumper=Plain))
    return path


def node_commands(params_file: Path, controller: str, seed: int, workdir: Path,
                  record: str | Path | None = None, duration: float = 0.0,
                  plant: str = "sim", port: str | None = None, arm: bool = False,
                  cpus: str = "auto", compose: bool = False, view: int | None = None,
                  hardware: dict | None = None, pace: float = 0.0
                  ) -> list[tuple[str, list[str]]]:
    """The processes of the graph as ``ros2 run`` would start them: the configuration file,
    then a file with the command line's overrides (written into ``workdir``). With ``compose``
    one process, ``ros2 run hopper_bringup graph``, holds every node but the live view."""
    specs = node_specs(params_file, controller, seed, record, duration, plant, port, arm, cpus,
                       view, hardware, pace)
    return commands_for(specs, params_file, workdir, compose)


def commands_for(specs: list[dict], params_file: str | Path, workdir: Path,
                 compose: bool = False) -> list[tuple[str, list[str]]]:
    """:func:`node_commands` for the graph ``specs`` (from :func:`node_specs`)."""
    extra = write_overrides(workdir, {s["name"]: s["parameters"][1] for s in specs})
    files = ["--ros-args", "--params-file", str(params_file), "--params-file", str(extra)]
    alone = [s for s in specs if not compose or s["name"] == "view"]
    cmds = [(s["name"], [str(executable(s["package"], s["executable"])), *files]) for s in alone]
    if compose:
        names = ",".join(s["name"] for s in specs if s["name"] != "view")
        cmds.insert(0, ("graph", [str(executable("hopper_bringup", "graph")), "--nodes", names,
                                  *files]))
    return cmds


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def _option_ranges(args: argparse.Namespace) -> list[tuple[str, float, bool, str]]:
    """(option, value, in its range, the range) of the numeric options of ``hopper run``."""
    return [
        ("--duration", args.duration, 0.0 < args.duration < math.inf, "(0, inf) s"),
        ("--wall-limit", args.wall_limit, 0.0 < args.wall_limit < math.inf, "(0, inf) s"),
        ("--pace", args.pace, PACE[0] <= args.pace <= PACE[1],
         f"[{PACE[0]:g}, {PACE[1]:g}] {PACE_TEXT}"),
        ("--domain", args.domain, 0 <= args.domain <= MAX_DOMAIN, f"[0, {MAX_DOMAIN}] (a ROS "
         "domain id)")]


def run(args: argparse.Namespace) -> int:
    from hopper_bringup.config import default_config

    cfg = Path(args.params) if args.params else default_config()
    if not cfg.exists():
        print(f"hopper run: error: no such parameter file: {cfg}", file=sys.stderr)
        return 2
    bad = next((f"{name} {value}: allowed range is {allowed}"
                for name, value, ok, allowed in _option_ranges(args) if not ok), None)
    if bad:
        print(f"hopper run: error: {bad}", file=sys.stderr)
        return 2
    from hopper_runtime.dds import RANGE_ENV, local_range, use_profile

    use_profile()  # this process's listener and the nodes it starts (they inherit it)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), PYTHONUNBUFFERED="1",
               # synchronous publishing skips a thread hop per message: about 1.4x the
               # lockstep rate here (bench/bench_graph.py); a user's own setting wins
               RMW_FASTRTPS_PUBLICATION_MODE=os.environ.get("RMW_FASTRTPS_PUBLICATION_MODE",
                                                            "SYNCHRONOUS"),
               # this host only, unless you chose a range (hopper_runtime.dds)
               ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get(RANGE_ENV, local_range()))
    logdir = Path(tempfile.mkdtemp(prefix="hopper-run-"))
    procs: dict[str, subprocess.Popen] = {}
    rows: list = []
    failed = None
    from hopper_sim.params import params_from_yaml

    l0 = params_from_yaml(cfg, "plant").l0  # the configured robot's leg length
    from hopper_runtime.node import PARENT_ENV
    from hopper_runtime.sched import parse_cpus, pin_process

    try:
        chain_cpus, other_cpus = placement(args.cpus, runs_lockstep(cfg, args.plant),
                                           bool(args.record))
    except ValueError as exc:
        print(f"hopper run: error: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _interrupt)  # stopped as by Ctrl-C: the nodes, the summary
    listener = _Listener(env, rows, l0)  # listening before the graph starts: no hop is missed
    record = Path(args.record).resolve() if args.record else None
    if record is not None and record.exists():
        print(f"hopper run: error: --record {record} exists; give a new directory",
              file=sys.stderr)
        return 2
    if args.compose and args.plant != "sim":
        print("hopper run: error: --compose runs the simulator's graph; the hardware driver "
              "runs in a process of its own", file=sys.stderr)
        return 2
    if args.plant == "hardware" and not (args.port or args.can_interface):
        print("hopper run: error: --plant hardware needs --port (the controller's serial port, "
              "or the path ./hopper emulate printed) or --can-interface", file=sys.stderr)
        return 2
    hardware = {k: v for k, v in (("can_interface", args.can_interface),
                                  ("can_channel", args.can_channel),
                                  ("node_id", args.node_id),
                                  ("endpoints", str(Path(args.endpoints).resolve())
                                   if args.endpoints else "")) if v not in ("", None)}
    for name, cmd in node_commands(cfg, args.controller, args.seed, logdir, record,
                                   args.duration if args.plant == "sim" else 0.0, args.plant,
                                   args.port, args.arm, args.cpus, args.compose, args.view,
                                   hardware, args.pace):
        log = open(logdir / f"{name}.log", "wb")
        # detached from the terminal (a Ctrl-C there reaches this process only, which stops
        # the nodes in order), and it ends with this process however this one ends
        procs[name] = subprocess.Popen(cmd, env={**env, PARENT_ENV: str(os.getpid())},
                                       stdout=log, stderr=subprocess.STDOUT,
                                       start_new_session=True)
    if other_cpus:  # the launcher's own node off the control chain's CPU (only now: the nodes
        pin_process(parse_cpus(other_cpus))  # inherit the mask of the process that starts them)
    arming = "armed on the first command" if args.arm else "disarmed: call /driver/arm"
    what = "simulated" if args.plant == "sim" else f"wall clock, port {args.port}, {arming}"
    where = f", control chain on CPU {chain_cpus}" if chain_cpus else ""
    rt = realtime_priority(args.cpus, runs_lockstep(cfg, args.plant))
    where += f", control chain at SCHED_FIFO {rt}" if rt else ""
    where += ", composed in one process" if args.compose else ""
    where += f", Foxglove live view on ws://127.0.0.1:{args.view}" if args.view is not None \
        else ""
    print(f"hopper run: plant {args.plant}, controller {args.controller}, {args.duration} s "
          f"({what}), domain {args.domain}{where}, config {cfg} (logs: {logdir})", flush=True)
    try:
        failed = listener.watch(args, procs)
    except KeyboardInterrupt:  # SIGINT (Ctrl-C), or SIGTERM (_interrupt)
        print("\nhopper run: interrupted", flush=True)
    finally:
        codes = _stop(procs)
        closed = listener.close()
    for name, code in codes.items():
        if code not in (0, -signal.SIGINT) and failed is None:
            failed = name
    _report(rows, l0)
    if record and args.plant == "hardware":
        _audit(Path(record))
    rc = 0
    if failed:
        tail = (logdir / f"{failed}.log").read_text(errors="replace").strip().splitlines()[-8:]
        print(f"hopper run: node '{failed}' failed (exit {codes.get(failed)}); last lines:\n  "
              + "\n  ".join(tail), file=sys.stderr)
        rc = 1
    if not closed:  # the interpreter's own exit would wait for the hung middleware call
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(rc)
    return rc


def _audit(bag: Path) -> None:
    """Say where a hardware run's bag lacks torque writes the driver counted (hopper_bag.audit):
    a replay of those hops would act on the wrong torque."""
    from hopper_bag.audit import audit_writes
    from hopper_bag.repair import BagError

    try:
        a = audit_writes(bag)
    except (BagError, OSError, ValueError) as exc:
        print(f"hopper run: the bag could not be checked: {exc}", file=sys.stderr)
        return
    if a is not None and a.missing:
        print(f"hopper run: warning: the bag holds {a.recorded} of the {a.counted} torque writes "
              f"the driver had counted by its last report in it ({a.lost} in the recorder's "
              f"account of lost messages, {a.missing} neither): the recorder stopped short of "
              "the stream (a starved host? docs/limitations.md)", file=sys.stderr)


ARM_WAIT = 30.0  # s a hardware run with --arm waits for the driver to arm before its clock runs
LATE_MATCH = 5.0  # s the launcher waits at the end for a summary writer it has not matched
CLOSE_LIMIT = 5.0  # s the launcher's own node may take to close


class _Listener:
    """The launcher's own node: per-hop lines from /hopper/hop_summary, progress and the end
    from the plant's /diagnostics (1 Hz, and at once when it reaches run_until). Not /clock: a
    1 kHz subscription here cost about 45 % of a core, taken from the graph."""

    def __init__(self, env: dict[str, str], rows: list, l0: float) -> None:
        os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"],
                          ROS_AUTOMATIC_DISCOVERY_RANGE=env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions

        from hopper_msgs.msg import HopSummary

        self.rclpy = rclpy
        # the launcher takes SIGINT and SIGTERM itself (run: KeyboardInterrupt): rclpy's own
        # handler shut this context down from the signal, and the spin under way then raised
        # ExternalShutdownException or, caught between two calls, an RCLError
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("hopper_run")
        self.now = 0.0
        self.rows = rows
        self.l0 = l0
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.hop_sub = self.node.create_subscription(HopSummary, "/hopper/hop_summary",
                                                     self.on_hop, qos)
        self.finished = False
        self.last_hop_at = 0.0  # monotonic time of the newest hop summary
        self.driver_state = None
        self.driver_values: dict[str, str] = {}  # the driver's newest report
        self.armed_at: float | None = None  # monotonic time of the driver's first arming
        self.told_unarmed = False
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, 10)

    def on_hop(self, m) -> None:
        self.rows.append(m)
        print(f"hop {m.hop:3d}  apex {m.apex_height - self.l0:+.4f} m above l0  stance "
              f"{m.stance_duration:.3f} s  energy {m.motor_energy:6.2f} J  "
              f"mean power {m.mean_stance_power:5.1f} W", flush=True)

    def on_diag(self, m) -> None:
        for st in m.status:
            if st.name == "hopper/driver":  # hardware: time is the wall clock
                vals = {kv.key: kv.value for kv in st.values}
                self.driver_values = vals
                self.driver_state = vals.get("state", "?")
                since = vals.get("armed_for", "")
                if since and self.armed_at is None:  # the driver's own count, not this report's
                    self.armed_at = time.monotonic() - float(since)  # arrival (it may be late)
            if st.name == "hopper/plant":
                vals = {kv.key: kv.value for kv in st.values}
                self.now = float(vals.get("sim_time", self.now))
                self.finished = self.finished or vals.get("finished") == "true"

    def watch(self, args, procs) -> str | None:
        start = time.monotonic()
        last_print = start
        while not self.finished and self.now < args.duration:
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
            if args.plant == "hardware":
                self.now = self._hardware_time(args, start)
            for name, p in procs.items():
                if p.poll() is not None:
                    return name
            if time.monotonic() - last_print > 2.0:
                last_print = time.monotonic()
                if args.plant == "hardware":
                    print(f"  ... t = {self.now:.1f} s, driver {self.driver_state}", flush=True)
                else:
                    print(f"  ... t = {self.now:.2f} s simulated, {last_print - start:.1f} s "
                          "wall", flush=True)
            if time.monotonic() - start > args.wall_limit:
                print("hopper run: wall-clock limit reached", file=sys.stderr)
                return "plant"
        # the summary of the last hop may still be on its way; and where the controller's
        # summary writer has not matched this node yet (seen in fresh clones and on a busy CI
        # machine: the run hopped, this node printed no hop), the writer keeps the last 100
        # for a late reader. Matching is two-sided: this reader counting the writer does not
        # mean the writer has matched this reader, so no hop at all yet means waiting for the
        # history up to LATE_MATCH, whatever the count says
        quiet = 0.3
        matched_by = time.monotonic() + LATE_MATCH
        while True:
            seen = len(self.rows)
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
            now = time.monotonic()
            if len(self.rows) != seen:
                self.last_hop_at = now
            if now - self.last_hop_at >= quiet and (self.rows or now >= matched_by):
                break
            if now >= matched_by + LATE_MATCH:  # hops that keep coming (a leg still armed)
                break
        kind = "simulated" if args.plant == "sim" else "on the hardware"
        print(f"hopper run: {self.now:.2f} s {kind} in {time.monotonic() - start:.1f} s wall",
              flush=True)
        if self.driver_values:
            print(driver_timing(self.driver_values), flush=True)
        return None

    def _hardware_time(self, args, start: float) -> float:
        """The run's time on the hardware: with --arm from the driver's first report that it
        is armed (a driver waits for the recorder with --record, and connecting may take
        seconds on a busy machine: the duration is of armed running), and from the start
        where it does not arm within ARM_WAIT (said once); without --arm from the start."""
        now = time.monotonic()
        if self.armed_at is not None:
            return now - self.armed_at
        if not args.arm:
            return now - start
        if now - start <= ARM_WAIT:
            return 0.0
        if not self.told_unarmed:
            self.told_unarmed = True
            print(f"hopper run: the driver is not armed after {ARM_WAIT:.0f} s "
                  f"({self.driver_state}); the duration runs from now", file=sys.stderr)
        return now - start - ARM_WAIT

    def close(self) -> bool:
        """Destroy the node and shut its context down, at most CLOSE_LIMIT s (the nodes have
        ended by now): should the middleware hang in there, as it was seen to in a node at
        exit, say so and return False, and the process ends without waiting for it. Where the
        hung call holds the interpreter's lock, faulthandler writes the stacks and ends the
        process (exit 1) a little later."""
        import faulthandler
        import threading

        def close() -> None:
            self.node.destroy_node()
            self.rclpy.try_shutdown()

        faulthandler.dump_traceback_later(CLOSE_LIMIT + 5.0, exit=True)
        closing = threading.Thread(target=close, name="close", daemon=True)
        closing.start()
        closing.join(CLOSE_LIMIT)
        faulthandler.cancel_dump_traceback_later()
        if closing.is_alive():
            print(f"hopper run: the launcher's own node had not closed after {CLOSE_LIMIT:g} s "
                  "(the middleware); ending without it", file=sys.stderr, flush=True)
            return False
        return True


def _stop(procs: dict[str, subprocess.Popen], grace: float | None = None) -> dict[str, int]:
    """SIGINT to every node and wait; the recorder first: it takes what is still on its way
    while the writers live to repair a lost sample (hopper_bag.drain), then the others. A node
    still there after its grace (``grace``, default hopper_runtime.node.EXIT_GRACE) is sent
    STACK_SIGNAL, which writes where each of its threads is into its log, then killed (exit
    -9, a failure); one whose middleware hung at exit ends itself
    (hopper_runtime.node.EXIT_STUCK), which is said but is no failure of the run: whether its
    last messages reached the bag, the bag tells."""
    from hopper_runtime.node import EXIT_GRACE, EXIT_STUCK, EXIT_STUCK_AFTER, kill_with_stacks

    grace = EXIT_GRACE if grace is None else grace
    codes = {}
    for group in ([n for n in procs if n == "recorder"], [n for n in procs if n != "recorder"]):
        for name in group:
            if procs[name].poll() is None:
                procs[name].send_signal(signal.SIGINT)
        for name in group:
            try:  # the recorder: 30 s more for its drain_limit (10 s by default)
                procs[name].wait(timeout=grace + (30 if name == "recorder" else 0))
            except subprocess.TimeoutExpired:
                kill_with_stacks(procs[name])
                print(f"hopper run: node '{name}' had not ended {grace:g} s after SIGINT and was "
                      "killed; it was asked for its threads' stacks first (at the end of its "
                      "log, unless none of its threads got to run)", file=sys.stderr)
            codes[name] = procs[name].returncode
            if codes[name] == EXIT_STUCK:
                print(f"hopper run: node '{name}' hung in the middleware at exit and ended "
                      f"itself after {EXIT_STUCK_AFTER:g} s (its log has the stack)",
                      file=sys.stderr)
                codes[name] = 0
    return codes


def driver_timing(vals: dict[str, str]) -> str:
    """The driver's timing over the run, from its newest /diagnostics report: how its samples
    were answered (the sample -> command latency, and the share later than a control period)
    and how often it ran out of fresh commands. A chain that kept its period answers nearly
    every sample within it; a host that starved the chain shows here before in the hops."""
    answered = int(vals.get("commands_answered", "0"))
    late = int(vals.get("commands_later_than_period", "0"))
    share = f"{100.0 * late / answered:.1f}" if answered else "-"
    return (f"driver timing: {vals.get('samples', '0')} samples, {answered} commands answered "
            f"(latency p50 {vals.get('latency_p50_ms', '-')} ms, p99 "
            f"{vals.get('latency_p99_ms', '-')} ms, {share} % later than a period), "
            f"{vals.get('timeouts', '0')} command timeouts (zero torque), "
            f"{vals.get('zero_after_failed_read', '0')} zero torques after a failed read")


def _report(rows: list, l0: float) -> None:
    if not rows:
        print("hopper run: no hop completed")
        return
    last = rows[-5:]
    n = len(last)
    print(f"\nsummary: {len(rows)} hops; over the last {n}: apex "
          f"{sum(r.apex_height for r in last) / n - l0:.4f} m above l0, stance "
          f"{sum(r.stance_duration for r in last) / n:.3f} s, energy added per hop "
          f"{sum(r.motor_energy for r in last) / n:.2f} J, mean stance power "
          f"{sum(r.mean_stance_power for r in last) / n:.1f} W")


def add_subcommands(sub) -> None:
    r = sub.add_parser("run", help="start the node graph (plant, estimator, controller)")
    r.add_argument("--plant", choices=list(PLANTS), default="sim",
                   help="sim: the simulator; hardware: the driver on --port")
    r.add_argument("--port", help="hardware: serial port of the motor controller")
    r.add_argument("--can-interface", default="",
                   help="hardware: CANSimple on this python-can interface (socketcan, "
                   "udp_multicast) instead of ASCII on --port")
    r.add_argument("--can-channel", default="", help="hardware: CAN channel (can0; "
                   "udp_multicast: a multicast group)")
    r.add_argument("--node-id", type=int, default=None,
                   help="hardware: CAN node id of the motor axis (default 0)")
    r.add_argument("--endpoints", default="",
                   help="hardware, CAN: the board's flat_endpoints.json")
    r.add_argument("--arm", action="store_true",
                   help="hardware: arm the motor once the controller's first command arrives")
    r.add_argument("--controller", choices=["paper", "raibert", "height"], default="paper")
    r.add_argument("--duration", type=float, default=10.0,
                   help="seconds: simulated (sim) or of wall clock (hardware; with --arm "
                   "from the driver's arming, which waits for the recorder with --record)")
    r.add_argument("--params", help="one YAML for all nodes (default: embedded)")
    r.add_argument("--seed", type=int, default=1, help="sensor noise seed")
    r.add_argument("--record", metavar="DIR", help="record a rosbag2 (MCAP) bag into DIR (new)")
    r.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "42")))
    r.add_argument("--wall-limit", type=float, default=600.0, help="give up after [s]")
    r.add_argument("--cpus", default="auto",
                   help="CPU placement: auto (default; a lockstep simulation without --record: "
                   "plant, estimator and controller on the last CPU, the launcher on the "
                   "others; realtime, hardware or recording: the kernel's), none (the kernel's; "
                   "a 'cpus' in the YAML applies), or a CPU list for the control chain, e.g. 1")
    r.add_argument("--compose", action="store_true",
                   help="the simulator's nodes (and the recorder) in one process on one loop "
                   "(ros2 run hopper_bringup graph): a lockstep run several times faster, the "
                   "same streams; separate processes (the default) isolate the nodes")
    r.add_argument("--pace", type=float, default=0.0, metavar="X",
                   help="lockstep: at most X simulated seconds per wall second (1: real time, "
                   "to watch the run live; default 0: as fast as the chain answers); the same "
                   "streams either way")
    r.add_argument("--view", type=int, nargs="?", const=8765, metavar="PORT",
                   help="a live view for Foxglove: a WebSocket server (default port 8765) with "
                   "the contract topics and the leg's markers (ros2 run hopper_bag view)")
    r.set_defaults(func=run)
