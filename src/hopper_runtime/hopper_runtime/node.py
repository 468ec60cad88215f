"""A hopper node's main and the parameters every node has (ROS edge).

:func:`spin` / :func:`spin_nodes` are the nodes' ``main``: build the nodes, apply the ``cpus``
and ``rt_priority`` parameters, serve them on :class:`hopper_runtime.loop.HotLoop` until SIGINT
or SIGTERM, and clean up. :func:`declare` declares a parameter with its descriptor, and the QoS
helpers give the control chain's liveliness lease."""

from __future__ import annotations

import os
import signal
from typing import NoReturn

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.qos import DurabilityPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from hopper_runtime.sched import cpu_text, fifo_process, parse_cpus, pin_process

LEASE = 5.0  # s, default DDS liveliness lease of the graph's nodes (parameter liveliness_lease)


def declare_lease(node) -> float:
    """The ``liveliness_lease`` every node of the control chain has (one value for all, in the
    configuration's wildcard section: a reader asks for the lease its writers offer)."""
    return declare(node, "liveliness_lease", LEASE, "DDS liveliness lease [s]: a node that "
                   "asserts nothing for this long is taken for gone (a process stopped for "
                   "more than about a third of it, e.g. in a debugger, may be)", 0.1, 3600.0)


def live_qos_policies(lease: float) -> dict:
    """The QoSProfile arguments of an AUTOMATIC liveliness with ``lease`` [s]."""
    return {"liveliness": LivelinessPolicy.AUTOMATIC,
            "liveliness_lease_duration": Duration(nanoseconds=int(lease * 1e9))}


def stream_qos(lease: float = LEASE) -> QoSProfile:
    """Publishers of the 1 kHz streams: a reliable writer keeps 10 s of samples for a reader
    that falls behind (with depth 10 it overwrote them before the recorder writing a chunk had
    acked them; with 1 s, before a recorder starved of CPU time beside a hardware run had:
    thousands lost, where 10 s lost none, for 22-30 MB more in the driver), and offers
    liveliness with ``lease``: its process is alive while DDS asserts it."""
    return QoSProfile(depth=10_000, reliability=ReliabilityPolicy.RELIABLE,
                      **live_qos_policies(lease))


def watch_qos(lease: float = LEASE, depth: int = 10) -> QoSProfile:
    """Reliable, with liveliness ``lease``: a subscription with it gets liveliness events (the
    writer's process is taken for gone when DDS hears nothing of it for ``lease``), a publisher
    with it offers that lease."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      **live_qos_policies(lease))


STREAM_QOS = stream_qos()

# a recorder says here, once (latched), that it reads a writer on every stream of the control
# chain: a hardware driver told to wait for it arms only then (its samples go out disarmed
# before, and the controller's first commands would be lost to the bag)
RECORDER_READY = "/hopper/recorder/ready"
RECORDER_READY_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)


def log_at(logger, level: str, text: str) -> None:
    """Log ``text`` at ``level`` (info, warning, error), each severity from a call site of its
    own: an rclpy logger refuses a call site whose severity changes."""
    if level == "info":
        logger.info(text)
    elif level == "warning":
        logger.warning(text)
    else:
        logger.error(text)


def liveliness_events(on_alive_count):
    """Subscription event callbacks that pass a liveliness change's ``alive_count`` on."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return SubscriptionEventCallbacks(liveliness=lambda info: on_alive_count(info.alive_count))


def take_one(sub, with_info: bool = False):
    """A function that takes the next message of ``sub`` outside the executor (None: none
    waiting; with ``with_info``, the message and its info); for a node's ``on_exit``, when the
    loop no longer runs."""
    def take():
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        return taken if taken is None or with_info else taken[0]
    return take


def declare(node, name: str, default, description: str, lo: float | None = None,
            hi: float | None = None, read_only: bool = True):
    """A parameter declared with its description (and, with ``lo`` and ``hi``, its range, which
    ``ros2 param describe`` shows and rclpy holds every value to: an integer range for an
    integer default, rclpy checking a floating-point range on doubles only). A start-up value
    out of the range, or of another type, raises ValueError naming the parameter and what it
    allows, as the nodes' own checks do (rclpy's own exceptions left a traceback and exit code
    1)."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    integer = isinstance(default, int) and not isinstance(default, bool)
    if lo is not None and hi is not None:
        if integer:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi,
                                                            step=0.0)]
    try:
        return node.declare_parameter(name, default, desc).value
    except InvalidParameterValueException as exc:
        ends = [str(int(v)) if integer else f"{v:g}" for v in (lo, hi) if v is not None]
        allowed = f"allowed range is [{', '.join(ends)}]" if len(ends) == 2 else "refused"
        raise ValueError(f"{name}: {allowed} ({exc})") from None
    except InvalidParameterTypeException as exc:
        kind = "an integer" if integer else f"a {type(default).__name__}"
        raise ValueError(f"{name}: {kind} is required ({exc})") from None


class FirstAnswerHold:
    """The ``wait_for_subscribers`` parameter of a node of the chain (estimator, controller):
    its first answer waits until this many readers match its hot writer. A reader knows a
    writer before the writer knows the reader (discovery goes both ways, each on its own), so
    a recorder that listens to every stream (``hopper_bag`` says "ready" then) can still miss
    the first answer of a writer that has not yet matched it; not answered, a lockstep plant
    sends that sample again (``hopper_sim.plant_core.SEND_AGAIN_AFTER``)."""

    def __init__(self, node) -> None:
        n = declare(node, "wait_for_subscribers", 0, "hold the first answer until this many "
                    "readers match the hot writer (0: do not hold; in lockstep ./hopper run "
                    "--record sets 2, the next node and the recorder)", 0, 16)
        self.readers = n  # still to wait for; 0 once the first answer went out

    def holds(self, writer) -> bool:
        """True while ``writer`` has fewer readers than asked for (do not answer yet)."""
        if self.readers and writer.get_subscription_count() < self.readers:
            return True
        self.readers = 0
        return False


def apply_cpus(node, pin: bool = True) -> bool:
    """The ``cpus`` parameter every hopper node has: pin the node's process to those CPUs
    (with ``pin``; composed nodes share one process, pinned by the first that sets it).
    Returns whether it pinned.

    Lockstep is a chain of wake-ups (plant -> estimator -> controller -> plant), and on this
    2-core machine a wake-up across cores costs far more than one on the same core: with the
    three nodes on one CPU the lockstep graph ran 1.3-1.5x faster (bench/bench_graph.py).
    ``./hopper run --cpus`` sets it for the graph (default: a lockstep simulation's chain on
    one CPU when nothing records; see ``hopper_bringup.launcher.placement``)."""
    try:
        cpus = parse_cpus(declare(node, "cpus", "", "pin this node's process to these CPUs "
                                  "('1', '0,2', '0-3'; '' = no pinning)"))
    except ValueError as exc:
        fail(node, exc)
    if cpus is None or not pin:
        return False
    pin_process(cpus)
    node.get_logger().info(f"pinned to CPU {cpu_text(cpus)}")
    return True


def apply_rt_priority(node, apply: bool = True) -> bool:
    """The ``rt_priority`` parameter every hopper node has: with 1-99, every thread of the
    process but Fast DDS's asynchronous writer (:data:`hopper_runtime.sched.NOT_FIFO`) runs
    SCHED_FIFO at that priority (threads started later inherit it), so that a 1 kHz realtime
    loop is not put behind the machine's other work; a thread that spins there puts the
    process back on the normal scheduler, said in the log (:func:`fifo_process`). Refused (no
    permission, no real-time scheduling): said in the log, and the node runs on as it is."""
    try:
        prio = declare(node, "rt_priority", 0, "SCHED_FIFO priority of this node's process "
                       "(0 = the normal scheduler)", 0, 99)
    except ValueError as exc:
        fail(node, exc)
    if prio == 0 or not apply:
        return False
    try:
        fifo_process(prio, node.get_logger().error)
    except OSError as exc:
        node.get_logger().warning(f"rt_priority = {prio}: SCHED_FIFO refused ({exc}); "
                                  "running with the normal scheduler")
        return False
    node.get_logger().info(f"SCHED_FIFO priority {prio}")
    return True


DELIVER_LIMIT = 3.0  # s, that a stopping process waits for its readers' acknowledgements
BEST_EFFORT_FLUSH = 0.2  # s, for what the best-effort writers last sent to leave the host
TEARDOWN_LIMIT = 5.0  # s, for destroying the nodes and the context once delivered
EXIT_STUCK_AFTER = DELIVER_LIMIT + BEST_EFFORT_FLUSH + TEARDOWN_LIMIT + 0.5  # s: see _leave
EXIT_STUCK = -int(signal.SIGALRM)  # exit code of a process whose middleware hung at exit
ON_EXIT_LIMIT = 2.0  # s, the longest a node's on_exit may take (the plant's wait for a recorder)
# a process that has not ended this long after SIGINT is stuck where nothing ends it: the
# longest on_exit, the exit's own limit, a margin
EXIT_GRACE = ON_EXIT_LIMIT + EXIT_STUCK_AFTER + 10.0
# this signal writes every thread's stack into the node's log (faulthandler: also while a hung
# C call holds the interpreter's lock); a launcher sends it before it kills a stuck node
STACK_SIGNAL = signal.SIGUSR1
STACK_WAIT = 1.0  # s, for the stacks to be written before the kill


def stacks_on_signal() -> None:
    """From now on :data:`STACK_SIGNAL` writes every thread's stack to stderr, the process
    running on (what a node's main and ``./hopper`` do at their start)."""
    import faulthandler

    faulthandler.register(STACK_SIGNAL, all_threads=True)


# a launcher sets this to its pid in the environment of the nodes it starts: each then ends as
# on SIGTERM when the launcher dies, however it dies (:func:`stop_with_parent`)
PARENT_ENV = "HOPPER_STOP_WITH"


def stop_with_parent(stop: list[int]) -> bool:
    """Where :data:`PARENT_ENV` names this process's parent, have the kernel send SIGTERM when
    the parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``; also for a SIGKILL, which the parent
    cannot pass on), so that a killed launcher leaves no node running: the driver disarms, the
    recorder closes its bag. A parent already gone appends to ``stop`` at once. Return whether
    the request was made. The variable is taken out of the environment: what the node starts
    does not inherit it."""
    import ctypes

    pid = os.environ.pop(PARENT_ENV, "")
    if not pid:
        return False
    pr_set_pdeathsig = 1  # linux/prctl.h
    if ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0):
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG)")
    if os.getppid() != int(pid):  # the parent died before the request
        stop.append(1)
    return True


def kill_with_stacks(proc) -> None:
    """Ask the child ``proc`` (a ``subprocess.Popen`` of a node) for its threads' stacks
    (:data:`STACK_SIGNAL`), give it :data:`STACK_WAIT` to write them, then SIGKILL it and reap
    it."""
    import subprocess

    proc.send_signal(STACK_SIGNAL)
    try:
        proc.wait(timeout=STACK_WAIT)
    except subprocess.TimeoutExpired:
        pass
    proc.kill()
    proc.wait()


def deliver(nodes: list, limit: float) -> list[str]:
    """Wait, at most ``limit`` s in all, until every reader of the nodes' reliable writers has
    acknowledged what they published; return the topics still waiting. A reliable writer that
    is destroyed drops what a busy reader has not yet received, and the reader holds back
    everything after that gap, so a recorder still behind would lose the stopping node's last
    messages."""
    import time

    from rclpy.duration import Duration

    deadline = time.monotonic() + limit
    waiting = []
    for node in nodes:
        for pub in node.publishers:
            left = max(deadline - time.monotonic(), 0.0)
            if not pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                waiting.append(pub.topic_name)
    return waiting


def spin(factory, args: list[str] | None = None) -> None:
    """Jazzy's node main for one node: :func:`spin_nodes` with ``[factory]``."""
    spin_nodes([factory], args)


def spin_nodes(factories: list, args: list[str] | None = None) -> None:
    """Build the nodes (one process, one context) and serve them on one loop until SIGINT or
    SIGTERM, which only set a flag: the callback that runs finishes (a plant step is never cut
    in half, a KeyboardInterrupt never lands in compiled code), then the nodes are cleaned up
    and the process exits 0.

    Each ``factory()`` builds a node; the first ``cpus`` parameter that is set pins the process
    (:func:`apply_cpus`). ``on_exit()``, if a node has it, runs before the nodes are destroyed,
    in the order of ``factories`` (the recorder, last, finishes its bag there). Nodes that list
    ``hot_subscriptions`` are served by :class:`hopper_runtime.loop.HotLoop`, which also
    delivers the hot path's bytes between composed nodes in the process. :data:`STACK_SIGNAL`
    writes every thread's stack into the log. A node started by a launcher ends with it
    (:func:`stop_with_parent`)."""
    import gc

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from hopper_runtime.dds import use_profile
    from hopper_runtime.loop import HotLoop, check_rclpy

    stop: list[int] = []
    use_profile()  # before the process's first participant: Fast DDS reads it then
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    stop_with_parent(stop)
    stacks_on_signal()
    nodes: list = []
    try:
        for factory in factories:
            nodes.append(factory())
        pinned = prioritised = False
        for node in nodes:
            pinned = apply_cpus(node, pin=not pinned) or pinned
            prioritised = apply_rt_priority(node, apply=not prioritised) or prioritised
        # what start-up built stays: the collector no longer walks it (a full collection of
        # the interpreter's and rclpy's objects in the loop is a pause of milliseconds)
        gc.collect()
        gc.freeze()
        check_rclpy(nodes[0].get_logger())
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        if any(getattr(node, "hot_subscriptions", None) for node in nodes):
            HotLoop(nodes, executor).run(stop)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        for node in nodes:
            getattr(node, "on_exit", lambda: None)()
        _leave(nodes, rclpy)


def fail(node, exc: Exception) -> NoReturn:
    """Refuse a bad parameter: log it, destroy the half-made node (left to the interpreter's
    exit, its handles would go after the context's shutdown: a controller refusing its
    parameter once hung there, in native code, until killed 60 s later), exit 2."""
    node.get_logger().fatal(f"bad parameter: {exc}")
    node.destroy_node()
    raise SystemExit(2) from exc


def _leave(nodes: list, rclpy) -> None:
    """Deliver what the nodes published (:func:`deliver`), destroy them and shut the context
    down. Should the middleware hang in there (seen once: a stopped plant not gone 10 s after
    SIGINT, with nothing in its log), faulthandler's own thread writes every thread's stack into
    the log past the delivery's and the teardown's limits, and SIGALRM ends the process after
    :data:`EXIT_STUCK_AFTER` s, with an exit code that says so (:data:`EXIT_STUCK`): no Python
    code runs while a hung middleware call holds the interpreter's lock, but a signal's default
    action needs none."""
    import faulthandler
    import time

    signal.signal(signal.SIGALRM, signal.SIG_DFL)
    signal.setitimer(signal.ITIMER_REAL, EXIT_STUCK_AFTER)
    faulthandler.dump_traceback_later(DELIVER_LIMIT + 1.0)
    if nodes:
        unacked = deliver(nodes, DELIVER_LIMIT)
        if unacked:
            nodes[0].get_logger().warning(
                f"exit: {', '.join(unacked)} not acknowledged by every reader within "
                f"{DELIVER_LIMIT:g} s; a reader that was behind misses the last messages")
        time.sleep(BEST_EFFORT_FLUSH)
    faulthandler.dump_traceback_later(TEARDOWN_LIMIT)
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    # what is left is the interpreter's exit (the nodes' mains end here), which the alarm
    # covers too, from now
    signal.setitimer(signal.ITIMER_REAL, EXIT_STUCK_AFTER)
    faulthandler.cancel_dump_traceback_later()
