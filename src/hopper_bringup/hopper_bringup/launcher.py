"""``./hopper run``: the whole graph as separate processes, one YAML, live per-hop lines."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

NODES = [("hopper_sim", "plant"), ("hopper_control", "estimator"),
         ("hopper_control", "controller")]


def executable(pkg: str, exe: str) -> Path:
    """Where ``ros2 run pkg exe`` looks."""
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(pkg)) / "lib" / pkg / exe


def node_commands(params_file: Path, controller: str, seed: int) -> list[tuple[str, list[str]]]:
    """The processes and arguments of the graph (shared with launch/hopper.launch.py)."""
    cmds = []
    for pkg, exe in NODES:
        args = [str(executable(pkg, exe)), "--ros-args", "--params-file", str(params_file)]
        if exe == "plant":
            args += ["-p", f"seed:={seed}"]
        # estimator and controller work on the samples' stamps, not on a clock: no /clock
        # subscription (use_sim_time) in the hot loop
        if exe == "controller":
            args += ["-p", f"law:={controller}"]
        cmds.append((exe, args))
    return cmds


def run(args: argparse.Namespace) -> int:
    from hopper_bringup.cli import default_config

    cfg = Path(args.params) if args.params else default_config()
    if not cfg.exists():
        print(f"hopper run: error: no such parameter file: {cfg}", file=sys.stderr)
        return 2
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain), PYTHONUNBUFFERED="1",
               ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE",
                                                            "LOCALHOST"))
    logdir = Path(tempfile.mkdtemp(prefix="hopper-run-"))
    procs: dict[str, subprocess.Popen] = {}
    for name, cmd in node_commands(cfg, args.controller, args.seed):
        log = open(logdir / f"{name}.log", "wb")
        procs[name] = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                       start_new_session=True)
    print(f"hopper run: plant sim, controller {args.controller}, {args.duration} s of simulated "
          f"time, domain {args.domain}, config {cfg} (logs: {logdir})", flush=True)
    rows: list = []
    failed = None
    try:
        failed = _watch(args, env, procs, rows)
    except KeyboardInterrupt:
        print("\nhopper run: interrupted", flush=True)
    finally:
        codes = _stop(procs)
    for name, code in codes.items():
        if code not in (0, -signal.SIGINT) and failed is None:
            failed = name
    _report(rows)
    if failed:
        tail = (logdir / f"{failed}.log").read_text(errors="replace").strip().splitlines()[-8:]
        print(f"hopper run: node '{failed}' failed (exit {codes.get(failed)}); last lines:\n  "
              + "\n  ".join(tail), file=sys.stderr)
        return 1
    return 0


def _watch(args, env, procs, rows) -> str | None:  # noqa: ANN001
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"],
                      ROS_AUTOMATIC_DISCOVERY_RANGE=env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    import rclpy
    from hopper_msgs.msg import HopSummary
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    rclpy.init()
    node = rclpy.create_node("hopper_run")
    now = [0.0]
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)

    def on_hop(m: HopSummary) -> None:
        rows.append(m)
        print(f"hop {m.hop:3d}  apex {m.apex_height - 0.595:+.4f} m above l0  stance "
              f"{m.stance_duration:.3f} s  energy {m.motor_energy:6.2f} J  "
              f"mean power {m.mean_stance_power:5.1f} W", flush=True)

    node.create_subscription(HopSummary, "/hopper/hop_summary", on_hop, qos)
    node.create_subscription(Clock, "/clock", lambda m: now.__setitem__(
        0, m.clock.sec + m.clock.nanosec * 1e-9), 10)
    start = time.monotonic()
    last_print = start
    try:
        while now[0] < args.duration:
            rclpy.spin_once(node, timeout_sec=0.05)
            for name, p in procs.items():
                if p.poll() is not None:
                    return name
            if time.monotonic() - last_print > 2.0:
                last_print = time.monotonic()
                print(f"  ... t = {now[0]:.2f} s simulated, {last_print - start:.1f} s wall",
                      flush=True)
            if time.monotonic() - start > args.wall_limit:
                print("hopper run: wall-clock limit reached", file=sys.stderr)
                return "plant"
        print(f"hopper run: {now[0]:.2f} s simulated in {time.monotonic() - start:.1f} s wall",
              flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return None


def _stop(procs: dict[str, subprocess.Popen]) -> dict[str, int]:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes = {}
    for name, p in procs.items():
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        codes[name] = p.returncode
    return codes


def _report(rows: list) -> None:
    if not rows:
        print("hopper run: no hop completed")
        return
    last = rows[-5:]
    n = len(last)
    print(f"\nsummary: {len(rows)} hops; over the last {n}: apex "
          f"{sum(r.apex_height for r in last) / n - 0.595:.4f} m above l0, stance "
          f"{sum(r.stance_duration for r in last) / n:.3f} s, energy added per hop "
          f"{sum(r.motor_energy for r in last) / n:.2f} J, mean stance power "
          f"{sum(r.mean_stance_power for r in last) / n:.1f} W")


def add_subcommands(sub) -> None:  # noqa: ANN001
    r = sub.add_parser("run", help="start the node graph (plant, estimator, controller)")
    r.add_argument("--plant", choices=["sim"], default="sim", help="which plant (sim)")
    r.add_argument("--controller", choices=["paper", "raibert", "height"], default="paper")
    r.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    r.add_argument("--params", help="one YAML for all nodes (default: embedded)")
    r.add_argument("--seed", type=int, default=1, help="sensor noise seed")
    r.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "42")))
    r.add_argument("--wall-limit", type=float, default=600.0, help="give up after [s]")
    r.set_defaults(func=run)
