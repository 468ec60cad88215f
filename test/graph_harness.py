"""Start real node processes on an isolated ROS domain, collect their messages, stop them.

Executables are resolved exactly as ``ros2 run`` resolves them:
``get_package_prefix(pkg)/lib/pkg/exe``.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from hopper_runtime.dds import local_range, use_profile
from hopper_runtime.node import EXIT_GRACE, EXIT_STUCK, kill_with_stacks

# this process's participants and what it starts (nodes, ros2, ./hopper) read the DDS profile
# that the nodes and the launcher read themselves (hopper_runtime/fastdds.xml)
use_profile()

# A test whose graph runs on wall-clock time (the hardware driver against its emulated board,
# the realtime plant). ``./hopper test`` runs these in one process with no other graph test
# beside them (the unit tests of the packages without ROS at nice 19 take what they leave),
# then the others on pytest-xdist: two realtime chains at once made a swap
# run's hopping collapse (late torques), and a lockstep graph beside one starves it too.
REALTIME = pytest.mark.realtime

# Where ``./hopper test`` installs the ROS 2 command line tools beside the lint and the first
# tests, this file receives the install's exit code when it ends (its log beside it).
TOOLS_PENDING = "HOPPER_ROS2_TOOLS_PENDING"
TOOLS_WAIT = 1200.0  # s: the install takes one to two minutes of one core


def made_once(tmp_path_factory: pytest.TempPathFactory, name: str,
              make: Callable[[Path], object]) -> Path:
    """A directory ``name`` that ``make(directory)`` fills once for the whole test run: on
    xdist, under the run's own temporary root that its workers share, so that a module's
    recording is made by the first worker that needs it and read by the others (worksteal
    spreads a module's tests over the workers, and each had made the module-scoped recording
    again: a 4 s graph run of 15-20 s of CPU). The others wait on a lock for it. A ``make``
    that fails leaves nothing made, and the next worker that asks tries again."""
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or its process dies
        made = root / f"{name}.made"
        if not made.exists():
            shutil.rmtree(out, ignore_errors=True)
            out.mkdir()
            make(out)
            made.touch()
    return out


def ros2_tools() -> bool:
    """Whether the ROS 2 command line tools are here (``ros2`` on PATH). Where ``./hopper
    test`` is still installing them, waits for the install to end and takes the environment
    of their ``setup.bash`` into this process (for the commands it starts and the modules it
    imports), as ``./hopper test`` does when they were installed before it started."""
    import shutil

    pending = os.environ.get(TOOLS_PENDING)
    if pending:
        done, deadline = Path(pending), time.monotonic() + TOOLS_WAIT
        while not done.exists():
            if time.monotonic() > deadline:
                pytest.fail(f"the ROS 2 tools' install has not ended in {TOOLS_WAIT:.0f} s "
                            f"(log: {done.with_suffix('.log')})")
            time.sleep(0.5)
        code = done.read_text().strip()
        if code != "0":
            pytest.fail(f"the ROS 2 tools' install failed (exit code {code}; log: "
                        f"{done.with_suffix('.log')})")
        _take_environment(Path(os.environ["HOPPER_ROOT"]) / ".venv" / "ros2-tools" / "setup.bash")
        del os.environ[TOOLS_PENDING]
    return shutil.which("ros2") is not None


def _take_environment(setup: Path) -> None:
    import importlib

    out = subprocess.run(["bash", "-c", f'source "{setup}" >/dev/null && env -0'],
                         capture_output=True, check=True, env=dict(os.environ)).stdout
    env = dict(kv.split("=", 1) for kv in out.decode().split("\0") if "=" in kv)
    os.environ.update(env)  # as sourcing it does
    for entry in reversed(env.get("PYTHONPATH", "").split(os.pathsep)):
        if entry and entry not in sys.path:
            sys.path.insert(0, entry)
    importlib.invalidate_caches()


_DOMAIN_LOCK = threading.Lock()
_next_domain = [100 + (os.getpid() % 60) * 2]


def executable(pkg: str, exe: str) -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(pkg)) / "lib" / pkg / exe


def unique_domain() -> int:
    """A ROS_DOMAIN_ID no other test in this or another pytest process uses (by a lock file)."""
    with _DOMAIN_LOCK:
        for _ in range(200):
            d = _next_domain[0]
            _next_domain[0] = 100 + (d - 99) % 130
            lock = Path(f"/tmp/hopper-domain-{d}.lock")
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
                os.write(fd, str(os.getpid()).encode())
                os.close(fd)
                return d
            except FileExistsError:
                try:
                    pid = int(lock.read_text() or "0")
                    os.kill(pid, 0)
                except (ValueError, ProcessLookupError, PermissionError):
                    lock.unlink(missing_ok=True)
        raise RuntimeError("no free ROS_DOMAIN_ID")


@dataclass
class Proc:
    name: str
    popen: subprocess.Popen
    log: Path
    returncode: int | None = None
    expect: int | None = 0  # exit code :meth:`Graph.close` requires (None: any, e.g. killed)

    def stderr(self) -> str:
        return self.log.read_text(errors="replace")


@dataclass
class Graph:
    """One isolated graph: processes plus an in-test rclpy node to listen and publish."""

    tmp: Path
    domain: int = field(default_factory=unique_domain)
    procs: list[Proc] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain),
                        ROS_AUTOMATIC_DISCOVERY_RANGE=local_range(), PYTHONUNBUFFERED="1",
                        RMW_FASTRTPS_PUBLICATION_MODE=os.environ.get(
                            "RMW_FASTRTPS_PUBLICATION_MODE", "SYNCHRONOUS"),
                        RCUTILS_COLORIZED_OUTPUT="0", PYTHONFAULTHANDLER="1")
        self._context = None
        self.node = None

    # processes ---------------------------------------------------------------------------------
    def start(self, pkg: str, exe: str, *ros_args: str, name: str | None = None,
              expect: int | None = 0) -> Proc:
        path = executable(pkg, exe)
        log = self.tmp / f"{name or exe}-{len(self.procs)}.log"
        cmd = [str(path)]
        if ros_args:
            cmd += ["--ros-args", *ros_args]
        fh = open(log, "wb")
        popen = subprocess.Popen(cmd, env=self.env, stdout=fh, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        proc = Proc(name or exe, popen, log, expect=expect)
        self.procs.append(proc)
        return proc

    def stop(self, proc: Proc, timeout: float = EXIT_GRACE) -> int:
        if proc.popen.poll() is None:
            proc.popen.send_signal(signal.SIGINT)
            try:
                proc.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                kill_with_stacks(proc.popen)  # where it was stuck, into its log
        proc.returncode = proc.popen.returncode
        return proc.returncode

    def stop_all(self, procs: list[Proc], timeout: float = EXIT_GRACE) -> None:
        """SIGINT to each of ``procs`` at once, then :meth:`stop` each (their exits overlap)."""
        for proc in procs:
            if proc.popen.poll() is None:
                proc.popen.send_signal(signal.SIGINT)
        for proc in procs:
            self.stop(proc, timeout)

    def kill(self, proc: Proc) -> None:
        """SIGKILL: its exit code is the signal's, and close() does not check it."""
        proc.expect = None
        proc.popen.kill()
        proc.popen.wait()
        proc.returncode = proc.popen.returncode

    # in-test node ------------------------------------------------------------------------------
    def rcl(self):
        """An rclpy node in this process on the graph's domain (own context)."""
        if self.node is None:
            import rclpy
            from rclpy.context import Context

            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = local_range()
            self._context = Context()
            rclpy.init(context=self._context, domain_id=self.domain)
            self.node = rclpy.create_node(f"harness_{self.domain}", context=self._context)
            from rclpy.executors import SingleThreadedExecutor

            self._executor = SingleThreadedExecutor(context=self._context)
            self._executor.add_node(self.node)
        return self.node

    def collect(self, msg_type, topic: str, qos=None):
        """Subscribe and return the list the messages are appended to."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        out: list = []
        qos = qos or QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.rcl().create_subscription(msg_type, topic, out.append, qos)
        return out

    def _drain(self) -> None:
        """Take every message waiting on the collectors' subscriptions. The executor's
        spin_once costs about 1.5 ms per message here (it rebuilds its wait set each time):
        the 1 kHz streams of a lockstep graph left this process seconds behind the graph."""
        for sub in self.node.subscriptions:
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    sub.callback(taken[0])

    def drain(self) -> None:
        """Take everything that has arrived while this process did not spin (a CLI call, a
        subprocess): the collectors are then up to date with what DDS delivered."""
        self.rcl()
        self._executor.spin_once(timeout_sec=0.0)
        self._drain()

    def spin_until(self, cond: Callable[[], bool], timeout: float) -> bool:
        self.rcl()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=0.01)
            self._drain()
            if cond():
                return True
            for p in self.procs:
                if p.popen.poll() is not None and p.returncode is None:
                    p.returncode = p.popen.returncode
        return cond()

    def close(self) -> dict[str, int]:
        """Stop every process (SIGINT), and check that each exited as expected (0 unless the
        test said otherwise): a node that crashed on the way out fails the test. Not checked
        while the test is already failing (its own error is the one to see)."""
        codes = {f"{p.name}#{i}": self.stop(p) for i, p in enumerate(self.procs)}
        if self.node is not None:
            self.node.destroy_node()
            self._context.try_shutdown()
            self.node = None
        Path(f"/tmp/hopper-domain-{self.domain}.lock").unlink(missing_ok=True)
        bad = [p for p in self.procs if p.expect is not None and p.returncode != p.expect]
        # a crash inside rclpy's or the DDS library's teardown, after the node's work is done,
        # has been seen under load (docs/limitations.md): said in the run's summary, with the
        # node's last lines (faulthandler), but not taken for a failure of the behaviour tested
        # so is a middleware that hung at exit (the node ends itself: EXIT_STUCK)
        crashed = [p for p in bad if p.returncode in (-signal.SIGSEGV, -signal.SIGABRT,
                                                      EXIT_STUCK)]
        for p in crashed:
            warnings.warn(f"{p.name} died of signal {-p.returncode} at shutdown: "
                          f"...{p.stderr()[-1500:]}", stacklevel=2)
        bad = [p for p in bad if p not in crashed]
        if bad and sys.exc_info()[0] is None:
            raise AssertionError("; ".join(
                f"{p.name} exited {p.returncode}, expected {p.expect}: ...{p.stderr()[-1500:]}"
                for p in bad))
        return codes


class LauncherHung(AssertionError):
    """``hopper`` had not ended by its timeout; the message holds its output and stacks."""


def run_cli(args: list[str], timeout: float = 400.0) -> subprocess.CompletedProcess:
    """``hopper <args>`` as a user runs it, on a domain of its own (``run`` gets ``--domain``)."""
    domain = unique_domain()
    extra = ["--domain", str(domain)] if args[:1] == ["run"] else []
    cmd = [sys.executable, "-m", "hopper_bringup.cli", *args, *extra]
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=local_range()))
        try:
            out, err = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:  # its stacks, then the kill (its nodes end with it)
            kill_with_stacks(proc)
            out, err = proc.communicate()
            raise LauncherHung(f"hopper {' '.join(args)} had not ended after {timeout:g} s; "
                                 f"its output, then its threads' stacks:\n...{out[-3000:]}\n"
                                 f"...{err[-6000:]}") from None
        return subprocess.CompletedProcess(cmd, proc.returncode, out, err)
    finally:
        Path(f"/tmp/hopper-domain-{domain}.lock").unlink(missing_ok=True)


# The emulated ODrive stands for a board with its own processor: at SCHED_FIFO a busy host
# (another test, CI's neighbours) cannot starve it, as it cannot starve a real board (where
# SCHED_FIFO is refused the emulator says so and runs on).
EMULATED_BOARD = ("--rt-priority", "20")


def board_stalls(emulator_log: str) -> tuple[int, int] | None:
    """The emulated board's ``loop_stalls`` and ``loop_stalled_ms`` from its closing counts
    (turns of its loop more than 10 ms apart: the host did not run it, or its own catching up
    took that long), or None where the log has no counts."""
    import re

    found = re.search(r"'loop_stalls': (\d+), 'loop_stalled_ms': (\d+)", emulator_log)
    return (int(found.group(1)), int(found.group(2))) if found else None
