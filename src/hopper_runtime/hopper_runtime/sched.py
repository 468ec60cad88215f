"""Where and how a process runs: CPU lists, pinning, SCHED_FIFO (pure; no ROS)."""

from __future__ import annotations

import os
from collections.abc import Iterable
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


def fifo_process(prio: int) -> None:
    """Every thread of this process on SCHED_FIFO at ``prio`` (1-99; threads started later
    inherit it), but those named in :data:`NOT_FIFO`. Raises OSError (PermissionError) where
    real-time scheduling is refused."""
    for tid in os.listdir("/proc/self/task"):
        if thread_name(tid).startswith(NOT_FIFO):
            continue
        try:
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(prio))
        except ProcessLookupError:  # the thread ended meanwhile
            pass
