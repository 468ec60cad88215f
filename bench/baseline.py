"""A benchmark's baseline in a process of its own, so that the process that times the compiled
engine is never forked: a fork leaves the parent's memory shared, and the parent's next
writes copy it page by page (about 13,000 page faults on the next batch sweep), a cost that no
user's run has.

``with server(work, *args) as conn:`` spawns ``work(conn, *args)``, waits for its "ready", and
on leaving sends None, which tells it to end. ``work`` calls :func:`forking` first, so that the
process pools it makes fork as a process's do by default on Linux (a spawned process's would
spawn, and its workers would start from nothing)."""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def server(work, *args) -> Iterator:
    conn, child_end = mp.Pipe()
    proc = mp.get_context("spawn").Process(target=work, args=(child_end, *args))
    proc.start()
    try:
        if conn.recv() != "ready":
            raise RuntimeError("the baseline's process did not start")
        yield conn
    finally:
        try:
            conn.send(None)
        except OSError:  # the server is gone (its error is on stderr)
            pass
        proc.join()


def forking() -> None:
    mp.set_start_method("fork", force=True)
