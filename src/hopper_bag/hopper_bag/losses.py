"""What a recorder did not get (pure; no ROS).

A DDS writer numbers its samples (the publication sequence number that rmw hands a reader with
each message). A recorder that falls behind its readers' history (``history_depth`` messages of
a topic not yet taken) loses the oldest; so does one whose writer dropped samples it had not
acknowledged. Either way the next message it takes skips numbers, and the skip says how many
are gone and between which two recorded messages. A bag keeps that account in rosbag2's
``custom_data`` (a string), under :data:`KEY`, so that its readers can tell a hole in the record
from a pause of the source."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

KEY = "hopper.lost_messages"
# the topics whose messages from before the recorder's stop were still waiting when its
# drain_limit ran out (a tail the account above cannot count)
UNFINISHED = "hopper.unfinished_topics"
MAX_SPANS = 1000  # per topic: beyond, the newest span is widened to the latest loss


@dataclass
class TopicLosses:
    lost: int = 0
    # [first stamp, last stamp] [ns] of the recorded messages on either side of each skip, and
    # how many were skipped; stamps of the messages' headers (none for a topic without one)
    spans: list[list[int]] = field(default_factory=list)


class Losses:
    """The account of one recording, topic by topic."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}  # the last sequence number taken
        self.topics: dict[str, TopicLosses] = {}

    def skipped(self, topic: str, seq: int) -> int:
        """How many of ``topic``'s messages were lost just before the one numbered ``seq``.
        The first message of a topic skips nothing (those before it went out before the
        recorder listened), and neither does a number at or below the last: a new writer (a
        node restarted) numbers from 1 again."""
        last = self.last.get(topic)
        self.last[topic] = seq
        if last is None or seq <= last:
            return 0
        return seq - last - 1

    def add(self, topic: str, n: int, before: int | None, after: int | None) -> None:
        """``n`` messages of ``topic`` lost between the recorded ones stamped ``before`` and
        ``after`` [ns] (None: the topic has no stamp)."""
        t = self.topics.setdefault(topic, TopicLosses())
        t.lost += n
        if before is None or after is None:
            return
        if len(t.spans) < MAX_SPANS:
            t.spans.append([before, after, n])
        else:
            last = t.spans[-1]
            last[1], last[2] = max(last[1], after), last[2] + n

    def total(self) -> int:
        return sum(t.lost for t in self.topics.values())

    def summary(self) -> str:
        """``topic N, topic N`` (empty: nothing lost)."""
        return ", ".join(f"{name} {t.lost}" for name, t in self.topics.items() if t.lost)

    def to_text(self) -> str:
        return json.dumps({name: {"lost": t.lost, "spans": t.spans}
                           for name, t in self.topics.items() if t.lost}, separators=(",", ":"))


def from_custom_data(custom: dict | None) -> dict[str, TopicLosses]:
    """The account in a bag's ``custom_data`` (empty: the bag lost nothing, or its recorder
    kept no account). :class:`ValueError` for an entry that is not one."""
    text = (custom or {}).get(KEY)
    if not text:
        return {}
    try:
        data = json.loads(text)
        return {name: TopicLosses(int(v["lost"]), [[int(a), int(b), int(n)]
                                                   for a, b, n in v["spans"]])
                for name, v in data.items()}
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"custom_data {KEY}: not an account of lost messages: {exc}") from exc


def in_bag(mcap: Path) -> dict[str, TopicLosses]:
    """The account a bag keeps: rosbag2's metadata record in its MCAP file (the same as its
    ``metadata.yaml``). :class:`ValueError` as :func:`from_custom_data`."""
    import yaml
    from mcap.reader import make_reader

    with open(mcap, "rb") as fh:
        for record in make_reader(fh).iter_metadata():
            if record.name == "rosbag2":
                meta = yaml.safe_load(record.metadata.get("serialized_metadata", "")) or {}
                return from_custom_data(meta.get("custom_data"))
    return {}
