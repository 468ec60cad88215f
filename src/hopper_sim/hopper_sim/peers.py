"""Whether a lockstep plant's peers live (pure; no ROS).

A lockstep plant waits for the answer to each sample for as long as the node that gives it
lives, however long that takes: on a busy machine, or while the node is stopped (SIGSTOP) and
continued later, the run comes out the same. A peer is gone only by what the ROS graph says:
its stream's writer left the graph (a clean exit), or the DDS liveliness lease of a writer of
its process expired (a killed process keeps its place in the graph for a while, but stops
asserting liveliness). The liveliness is read on a low-rate "beacon" topic of the same process
whose writer offers the lease, so that the 1 kHz streams take commands from any writer, with
any QoS (a user's own controller, ``ros2 topic pub``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Peer:
    name: str                 # for messages: "controller", "estimator", "recorder"
    stream: str               # topic of the peer's stream that the plant depends on
    beacon: str               # topic of the same process whose writer offers the lease
    seen: bool = False        # the peer was there once (only a peer seen can be gone)
    alive: int | None = None  # beacon writers alive, from liveliness events (None: no event)

    def liveliness(self, alive_count: int) -> None:
        """A liveliness event on the beacon: ``alive_count`` of its writers assert it."""
        self.alive = alive_count
        self.seen = self.seen or alive_count > 0

    def gone(self, publishers: int) -> bool:
        """``publishers``: writers of the stream in the graph now. Gone: the peer was seen, and
        now has no writer in the graph or no live beacon writer."""
        if publishers > 0 and self.alive != 0:
            self.seen = True
            return False
        return self.seen
