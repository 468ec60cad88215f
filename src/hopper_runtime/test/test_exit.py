"""How a node process ends: a middleware call that hangs at exit while holding the interpreter's
lock still ends the process, with its stack in the log and the exit code that says so, and the
launcher tells that apart from a node that never stopped."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from hopper_runtime import node as rn

# a node whose exit blocks in C with the GIL held, as a hung DDS call does, in the delivery or in
# destroy_node (ctypes' PyDLL keeps the interpreter's lock during the call: no Python-level
# watchdog could run)
HUNG = textwrap.dedent("""
    import ctypes, os, sys
    from rclpy.node import Node
    import hopper_runtime.node as rn

    def hung_deliver(nodes, limit):
        print("delivering", flush=True)
        ctypes.PyDLL(None).sleep(60)

    if sys.argv[1] == "deliver":
        rn.deliver = hung_deliver

    class Hangs(Node):
        def __init__(self):
            super().__init__("hangs_at_exit")
            self.create_timer(0.01, lambda: None)
            print("built", flush=True)  # spin_nodes takes SIGINT from here on

        def on_exit(self):
            print("on_exit ran", flush=True)

        def destroy_node(self):
            print("tearing down", flush=True)
            if sys.argv[1] == "destroy":
                ctypes.PyDLL(None).sleep(60)
            super().destroy_node()

    rn.spin_nodes([Hangs])
    print("exited normally", flush=True)
""")


def _start(code: str, marker: str, *args: str, domain: int) -> subprocess.Popen:
    """The node process of ``code``, once it has printed the line ``marker``."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-c", code, *args], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    before = []
    while (line := proc.stdout.readline()) and line.strip() != marker:
        before.append(line)
    assert line, "".join(before)
    return proc


def _run(mode: str) -> tuple[int, str, float]:
    proc = _start(HUNG, "built", mode, domain=229)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    start = time.monotonic()
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out, time.monotonic() - start


@pytest.mark.parametrize("where", ["deliver", "destroy"])
def test_a_middleware_hang_at_exit_ends_the_process_with_its_stack_in_the_log(where):
    code, out, took = _run(where)
    assert code == rn.EXIT_STUCK, out
    assert "on_exit ran" in out and "exited normally" not in out
    assert ("tearing down" in out) == (where == "destroy")
    # faulthandler's dump names the hung frame and its caller
    frame = "hung_deliver" if where == "deliver" else "destroy_node"
    assert "Timeout" in out and frame in out and "_leave" in out, out
    # not the 60 s of the hang: the exit's own limit
    assert rn.EXIT_STUCK_AFTER <= took < rn.EXIT_STUCK_AFTER + 5.0, took


def test_a_teardown_that_does_not_hang_exits_zero_without_a_dump():
    code, out, _ = _run("none")
    assert code == 0, out
    assert "exited normally" in out and "Timeout" not in out


def _child(on_sigint: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import faulthandler, signal, sys, time
        faulthandler.register({rn.STACK_SIGNAL.value}, all_threads=True)  # as spin_nodes does
        signal.signal(signal.SIGINT, {on_sigint})
        print("up", flush=True)
        def waiting_forever():
            time.sleep(120)
        waiting_forever()
    """)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout.readline().strip() == "up"
    return proc


def test_the_launcher_says_a_stuck_teardown_and_fails_a_node_that_never_stops(capsys):
    from hopper_bringup.launcher import _stop

    procs = {"recorder": _child("lambda *a: sys.exit(0)"),
             "plant": _child("lambda *a: signal.alarm(1)"),  # ends as a hung teardown does
             "controller": _child("signal.SIG_IGN")}  # never stops
    codes = _stop(procs, grace=3.0)
    assert codes == {"recorder": 0, "plant": 0, "controller": -signal.SIGKILL}
    err = capsys.readouterr().err
    assert "'plant' hung in the middleware at exit" in err
    assert "'plant' had not ended" not in err and "'recorder'" not in err
    # the node that never stopped was asked for its stacks before the kill: its log says
    # where it waited
    assert "node 'controller' had not ended 3 s after SIGINT and was killed" in err, err
    out = procs["controller"].stdout.read()
    assert "Current thread" in out and "waiting_forever" in out, out
    assert "waiting_forever" not in procs["plant"].stdout.read()


def test_a_node_writes_its_threads_stacks_on_the_stack_signal_and_keeps_running():
    # a node stuck in a callback: C code that holds the interpreter's lock, so that SIGINT's
    # flag is never looked at; the stack signal still gets every thread's stack out
    code = textwrap.dedent("""
        import ctypes
        from rclpy.node import Node
        import hopper_runtime.node as rn

        class Stuck(Node):
            def __init__(self):
                super().__init__("stuck_in_a_callback")
                self.create_timer(0.2, self.stuck_callback)
                print("built", flush=True)

            def stuck_callback(self):
                print("stuck", flush=True)
                ctypes.PyDLL(None).sleep(60)

        rn.spin_nodes([Stuck])
    """)
    proc = _start(code, "stuck", domain=228)
    try:
        time.sleep(0.3)
        proc.send_signal(rn.STACK_SIGNAL)
        time.sleep(rn.STACK_WAIT)
        assert proc.poll() is None  # the dump does not end it
    finally:
        proc.kill()
    out, _ = proc.communicate(timeout=30)
    assert "stuck_callback" in out and "spin_nodes" in out, out


def _orphaned_node(tmp_path, stop_with_parent: bool) -> tuple[int, object]:
    """A node (HUNG's, with a teardown that does not hang) started by a parent process that is
    then SIGKILLed, as a test's timeout or the OOM killer ends a launcher: the node's pid and
    its log."""
    log = tmp_path / "node.log"
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import os, subprocess, sys, time
        env = dict(os.environ, ROS_DOMAIN_ID="227", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        if {stop_with_parent}:
            env[{rn.PARENT_ENV!r}] = str(os.getpid())
        node = subprocess.Popen([sys.executable, "-c", {HUNG!r}, "none"], env=env,
                                stdout=open({str(log)!r}, "w"), stderr=subprocess.STDOUT)
        print(node.pid, flush=True)
        time.sleep(120)
    """)], stdout=subprocess.PIPE, text=True)
    pid = int(parent.stdout.readline())
    end = time.monotonic() + 60
    while "built" not in log.read_text() and time.monotonic() < end:
        time.sleep(0.05)
    assert "built" in log.read_text(), log.read_text()
    parent.kill()
    parent.wait()
    return pid, log


def _gone(pid: int, within: float) -> bool:
    end = time.monotonic() + within
    while time.monotonic() < end:
        if not os.path.exists(f"/proc/{pid}") or \
                open(f"/proc/{pid}/stat").read().split(")")[1].split()[0] == "Z":
            return True
        time.sleep(0.05)
    return False


def test_a_node_ends_cleanly_when_its_launcher_is_killed(tmp_path):
    pid, log = _orphaned_node(tmp_path, stop_with_parent=True)
    assert _gone(pid, rn.EXIT_GRACE), log.read_text()
    out = log.read_text()
    # as after SIGINT: its on_exit ran (the driver disarms there) and the teardown finished
    assert "on_exit ran" in out and "exited normally" in out, out


def test_without_the_launchers_pid_a_node_outlives_its_killed_parent(tmp_path):
    pid, log = _orphaned_node(tmp_path, stop_with_parent=False)
    try:
        assert not _gone(pid, 3.0), log.read_text()
    finally:
        os.kill(pid, signal.SIGINT)
    assert _gone(pid, rn.EXIT_GRACE) and "exited normally" in log.read_text()


def test_a_node_that_refuses_its_parameter_and_then_hangs_at_the_interpreters_exit_ends():
    """The exit's alarm covers the interpreter's own exit too: a node that refuses a parameter
    (``fail``: its message, the half-made node destroyed, exit 2) and whose process then hangs
    in C while exiting (an exit handler here, as a middleware destructor that hangs there) ends
    after the exit's limit with the code that says so, not after the 60 s of the hang."""
    code = textwrap.dedent("""
        import atexit, ctypes
        from rclpy.node import Node
        import hopper_runtime.node as rn

        class Refuses(Node):
            def __init__(self):
                super().__init__("refuses_its_parameter")
                print("built", flush=True)
                atexit.register(ctypes.PyDLL(None).sleep, 60)
                rn.fail(self, ValueError("gain = 17: allowed range is [0, 16]"))

        rn.spin_nodes([Refuses])
    """)
    proc = _start(code, "built", domain=230)  # past the harness's 100-229
    start = time.monotonic()
    try:
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    took = time.monotonic() - start
    assert "bad parameter: gain = 17: allowed range is [0, 16]" in out, out
    assert proc.returncode == rn.EXIT_STUCK, (proc.returncode, out)
    assert took < rn.EXIT_STUCK_AFTER + 5.0, took
