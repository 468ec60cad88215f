"""Where and how a process runs: CPU lists, pinning, SCHED_FIFO (pure; no ROS)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path


def parse_cpus(text: str, name: str = "cpus") -> set[int] | None:
    """A CPU list as ``taskset -c`` writes it ('1', '0,2', '0-3', '0-1,3') -> the set of CPUs;
    '' -> None (no pinning). Every CPU must be one this process may run on."""
    text = str(text).strip()
    if not text:
        return None
    allowed = sorted(os.sched_getaffinity(0))
    have = cpu_text(allowed)
    cpus: set[int] = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.partition("-")
            cpus.update(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        cpus = set()
    if not cpus or not cpus <= set(allowed):
        raise ValueError(f"{name} = {text!r}: allowed: CPUs of {have} (this machine's, as "
                             "'1', '0,2' or '0-3'), or '' for no pinning")
    return cpus


def cpu_text(cpus: Iterable[int]) -> str:
    """[0, 1, 2, 5] -> '0-2,5'."""
    out: list[str] = []
    run: list[int] = []
    for c in sorted(cpus):
        if run and c != run[-1] + 1:
            out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
            run = []
        run.append(c)
    if run:
        out.append(f"{run[0]}-{run[-1]}" if len(run) > 1 else str(run[0]))
    return ",".join(out)


def pin_process(cpus: set[int]) -> None:
    """Every thread of this process (the interpreter's, rclpy's, the DDS library's) onto
    ``cpus``; threads started later inherit the mask of the thread that starts them."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except ProcessLookupError:  # the thread ended meanwhile
            pass


# threads left on the normal scheduler: Fast DDS's asynchronous writer thread (resends of the
# reliable writers, late joiners; the graph's own messages are published synchronously by the
# publishing thread). It can spin: on this machine it took a whole CPU for minutes in both the
# estimator and the controller of a CAN run (a busy loop in its flow controller has been
# reported to rmw_fastrtps), and at SCHED_FIFO that starved its process's main thread, which then
# neither served the chain nor took SIGINT
NOT_FIFO = ("dds.asyn",)


def thread_name(tid: int | str) -> str:
    """The name of this process's thread ``tid`` ('' if it has ended)."""
    try:
        return Path(f"/proc/self/task/{tid}/comm").read_text().strip()
    except OSError:
        return ""


# a thread of a SCHED_FIFO process may run this long without blocking: then the kernel sends
# SIGXCPU (RLIMIT_RTTIME's soft limit) and the process leaves SCHED_FIFO (:func:`fifo_process`).
# A thread of the control chain blocks at every sample (a millisecond); one that spins, at
# real-time priority, would starve everything else on its CPU for as long as it spins
RT_SPIN_LIMIT = 1.0  # s
# where that cannot be done (the spinning thread holds the interpreter's lock, so that no
# handler runs), the kernel kills the process at the hard limit
RT_KILL_LIMIT = 3.0  # s


def _cpu_ticks(tid: str) -> int:
    try:
        fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])  # utime, stime


def normal_process() -> list[str]:
    """Every thread of this process that is on SCHED_FIFO back on the normal scheduler; their
    names, the busiest (CPU time) first."""
    moved = []
    for tid in os.listdir("/proc/self/task"):
        try:
            if os.sched_getscheduler(int(tid)) == os.SCHED_FIFO:
                os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))
                moved.append((-_cpu_ticks(tid), thread_name(tid)))
        except ProcessLookupError:  # the thread ended meanwhile
            pass
    return [name for _, name in sorted(moved)]


def fifo_process(prio: int, say: Callable[[str], None] | None = None) -> None:
    """Every thread of this process on SCHED_FIFO at ``prio`` (1-99; threads started later
    inherit it), but those named in :data:`NOT_FIFO`. Raises OSError (PermissionError) where
    real-time scheduling is refused.

    Guarded: a thread that runs :data:`RT_SPIN_LIMIT` s without blocking puts the whole
    process back on the normal scheduler (SIGXCPU, from ``RLIMIT_RTTIME``), which ``say`` is
    told, with the threads' names (default: stderr); where the handler cannot run (it holds the
    interpreter's lock, or this is not the main thread, where none can be set), the kernel
    kills the process at :data:`RT_KILL_LIMIT` s."""
    import resource
    import signal
    import sys
    import threading

    def spun(_sig, _frame) -> None:
        names = normal_process()
        if names:
            (say or (lambda text: print(text, file=sys.stderr, flush=True)))(
                f"a thread ran {RT_SPIN_LIMIT:g} s at SCHED_FIFO without blocking: the process "
                f"is back on the normal scheduler, so that it cannot starve the host (its "
                f"threads on SCHED_FIFO, the busiest first: {', '.join(names)})")

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGXCPU, spun)
        soft = RT_SPIN_LIMIT
    else:  # no handler can be set from here: the kernel's own action, at the hard limit
        soft = RT_KILL_LIMIT
    resource.setrlimit(resource.RLIMIT_RTTIME, (int(soft * 1e6), int(RT_KILL_LIMIT * 1e6)))
    for tid in os.listdir("/proc/self/task"):
        if thread_name(tid).startswith(NOT_FIFO):
            continue
        try:
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(prio))
        except ProcessLookupError:  # the thread ended meanwhile
            pass
