"""When a recorder may stop (pure; no ROS).

A reliable writer repairs a lost sample only while it lives, and a reader holds back what follows
a gap until the repair comes, in order. A recorder that stops while the control chain's streams
disagree on their newest sample would lose what is still on its way, and the writers stopped
after it cannot have left it behind. So the recorder stops once every stream of the chain that
still has a writer has answered the newest sensor sample (the same stamp), or a time limit
passes (a writer that never answers)."""

from __future__ import annotations

import time
from collections.abc import Callable

QUIET = 0.3  # s: stopping, a topic that brought nothing for this long has nothing left


def behind(reference: int | None, newest: dict[str, int | None],
           alive: dict[str, bool]) -> list[str]:
    """The chain streams that have not answered the sample stamped ``reference`` [ns] (the newest
    of the first stream of the chain; None: nothing recorded, nothing to wait for). ``newest``
    gives each other stream's newest stamp (None: none yet), ``alive`` whether it has a writer:
    a stream without one is not waited for. Stamps are compared for equality, not order: a plant
    reset starts its clock at 0 again."""
    if reference is None:
        return []
    return [topic for topic, stamp in newest.items() if alive[topic] and stamp != reference]


def drain(takes: list[tuple[str, Callable, Callable]], late: Callable[[], list[str]],
          stop_ns: int, limit: float, clock: Callable[[], float] = time.monotonic,
          sleep: Callable[[float], None] = time.sleep) -> tuple[list[str], list[str]]:
    """Take what was published before the stop (``stop_ns``, the writers' clock), topic by
    topic, until every stream :func:`behind` names (``late()``) has answered, or ``limit`` [s]
    passes. ``takes``: (topic, take, record) with ``take()`` the next (message, rmw info) or
    None, ``record(message, info)`` the recorder's own callback. What was published after the
    stop is not recorded, but for a late stream's answers; a topic has nothing left from before
    the stop once one published after it was taken, or none came for QUIET s. Returns the
    streams still late and the topics still unfinished at the limit (both empty: done)."""
    past: set[str] = set()
    heard = dict.fromkeys((t for t, _, _ in takes), clock())
    end = clock() + limit
    while True:
        got = False
        waiting = set(late())
        now = clock()
        for topic, take, record in takes:
            if topic in past and topic not in waiting:
                continue
            # a stream still to answer is taken one by one until it does
            while (taken := take()) is not None:
                got = True
                heard[topic] = now
                if (taken[1].get("source_timestamp") or 0) > stop_ns:
                    past.add(topic)
                    if topic not in waiting:
                        break
                record(*taken)
                if topic in waiting or topic in past:
                    break
            else:
                if now - heard[topic] >= QUIET:
                    past.add(topic)
        waiting = set(late())
        if not waiting and len(past) == len(takes):
            return [], []
        if clock() >= end:
            return sorted(waiting), sorted(t for t, _, _ in takes if t not in past)
        if not got:
            sleep(0.002)
