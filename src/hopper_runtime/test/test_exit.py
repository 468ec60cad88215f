"""How a node process ends: a middleware teardown that hangs while holding the interpreter's lock
still ends the process, with its stack in the log and the exit code that says so, and the
launcher tells that apart from a node that never stopped."""

import os
import signal
import subprocess
import sys
import textwrap
import time

from hopper_runtime import node as rn

# a node whose destroy_node blocks in C with the GIL held, as a hung DDS teardown does (ctypes'
# PyDLL keeps the interpreter's lock during the call; a Python-level watchdog could not run)
HUNG = textwrap.dedent("""
    import ctypes, os, sys
    from rclpy.node import Node
    from hopper_runtime.node import spin_nodes

    class Hangs(Node):
        def __init__(self):
            super().__init__("hangs_at_exit")
            self.create_timer(0.01, lambda: None)

        def on_exit(self):
            print("on_exit ran", flush=True)

        def destroy_node(self):
            print("tearing down", flush=True)
            if sys.argv[1] == "hang":
                ctypes.PyDLL(None).sleep(60)
            super().destroy_node()

    spin_nodes([Hangs])
    print("exited normally", flush=True)
""")


def _run(mode: str) -> tuple[int, str, float]:
    env = dict(os.environ, ROS_DOMAIN_ID="229", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-c", HUNG, mode], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    time.sleep(3.0)  # built and spinning
    proc.send_signal(signal.SIGINT)
    start = time.monotonic()
    out, _ = proc.communicate(timeout=60)
    return proc.returncode, out, time.monotonic() - start


def test_a_teardown_that_hangs_holding_the_interpreter_ends_with_its_stack_in_the_log():
    code, out, took = _run("hang")
    assert code == rn.TEARDOWN_STUCK, out
    assert "on_exit ran" in out and "tearing down" in out and "exited normally" not in out
    # faulthandler's dump: the hung frame and the caller, named
    assert "Timeout" in out and "destroy_node" in out and "_teardown" in out, out
    # not the 60 s of the hang: the teardown limit, and the delivery before it (no readers)
    assert rn.TEARDOWN_LIMIT <= took < rn.TEARDOWN_LIMIT + 10.0, took


def test_a_teardown_that_does_not_hang_exits_zero_without_a_dump():
    code, out, _ = _run("ok")
    assert code == 0, out
    assert "exited normally" in out and "Timeout" not in out


def _child(on_sigint: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import signal, sys, time
        signal.signal(signal.SIGINT, {on_sigint})
        print("up", flush=True)
        time.sleep(120)
    """)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "up"
    return proc


def test_the_launcher_says_a_stuck_teardown_and_fails_a_node_that_never_stops(monkeypatch,
                                                                               capsys):
    from hopper_bringup.launcher import _stop

    monkeypatch.setattr(rn, "EXIT_GRACE", 3.0)
    procs = {"recorder": _child("lambda *a: sys.exit(0)"),
             "plant": _child("lambda *a: signal.alarm(1)"),  # ends as a hung teardown does
             "controller": _child("signal.SIG_IGN")}  # never stops
    codes = _stop(procs)
    assert codes == {"recorder": 0, "plant": 0, "controller": -signal.SIGKILL}
    err = capsys.readouterr().err
    assert "'plant' had delivered everything" in err and "'controller'" not in err
