"""``ros2 run hopper_bag recorder --ros-args -p output:=DIR``: record topics into a rosbag2
(MCAP) directory. Messages are taken serialized (no deserialize/serialize round trip); the log
time is the receive time, the messages' own header stamps keep the sample time."""

from __future__ import annotations

import time

from builtin_interfaces.msg import Time
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from hopper_bag.drain import behind, drain
from hopper_bag.losses import KEY, UNFINISHED, Losses
from hopper_bag.msgdef import msg_class
from hopper_bag.recording import CHAIN, DEFAULT_TOPICS, LATCHED, declare_recording
from hopper_bag.writer import BagWriter, qos_dict
from hopper_msgs.msg import LegSensors
from hopper_runtime.node import (
    RECORDER_READY,
    RECORDER_READY_QOS,
    declare_lease,
    fail,
    spin,
    take_one,
    watch_qos,
)

PROGRESS_EVERY = 20  # sensor samples between progress reports (see hopper_sim.recorder_pace)
LOST_EVERY = 5.0  # s: lost messages are said at most this often while recording


class Recorder(Node):
    def __init__(self, **options) -> None:
        super().__init__("recorder", **options)
        try:
            out, topics, self.drain_limit, depth = declare_recording(self)
        except ValueError as exc:
            fail(self, exc)
        known = dict(DEFAULT_TOPICS)
        self.bag = BagWriter(out)
        self.losses = Losses()
        self.told_lost = 0.0  # monotonic time of the last warning of lost messages
        # every message is taken outside the executor (hopper_runtime.loop): spin_once per message
        # cost the recorder a third of a core at 1,000 msg/s and lost samples of a lockstep run
        self.hot_subscriptions = []
        for topic in topics:
            latched = topic in LATCHED
            qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                             else DurabilityPolicy.VOLATILE)
            self.bag.add_topic(topic, known[topic], [qos_dict(
                durability="transient_local" if latched else "volatile", depth=depth)])
            self.hot_subscriptions.append(self.create_subscription(
                msg_class(known[topic]), topic,
                lambda data, info, topic=topic: self.on_message(topic, data, info), qos,
                raw=True))
        self.subs = dict(zip(topics, self.hot_subscriptions))
        self.sensor_count = 0
        # a lockstep plant sends a sample again when an answer may have been lost, and the chain
        # answers it with the same bytes: the bag keeps one copy of each
        self.last: dict[str, bytes] = {}
        self.repeats = 0
        # a lockstep plant holds for a recorder that falls behind, for as long as it lives
        self.pub_progress = self.create_publisher(Time, "/hopper/recorder/progress",
                                                  watch_qos(declare_lease(self)))
        # a lockstep plant that waits for a recorder starts on its first report: the recorder
        # says "ready" (a report of sample time 0) until it reads a writer on every stream of
        # the chain it records, so that no stream's first samples go out before it listens
        # (topic, subscription) of the chain's streams it records, in the chain's order
        self.chain = sorted(((t, s) for t, s in zip(topics, self.hot_subscriptions)
                             if t in CHAIN), key=lambda ts: CHAIN.index(ts[0]))
        self.types = {t: msg_class(known[t]) for t in topics}
        # writers in this process (composed nodes), by topic; set by hopper_runtime.loop: they
        # hand their bytes over in the process and stop with the recorder, so are not waited for
        self.local_writers: dict[str, int] = {}
        # and, once, latched, for a hardware driver that arms only when the bag will hold the
        # run from its first command (its disarmed samples come before: the report above,
        # which waits for no sample yet, does not fit it)
        self.pub_ready = self.create_publisher(Time, RECORDER_READY, RECORDER_READY_QOS)
        self.told_ready = False
        self.create_timer(0.05, self.say_ready)
        self.get_logger().info(f"recording {len(topics)} topics into {out}")

    def say_ready(self) -> None:
        if self.told_ready and self.sensor_count:  # both said: nothing more to ask the graph
            return
        reads_all = all(s.get_publisher_count() for _, s in self.chain)
        if self.sensor_count == 0 and reads_all:
            self.pub_progress.publish(Time())
        # a hardware driver (the only writer of the torque writes) arms on "ready": its first
        # writes go into the bag too
        writes = self.subs.get("/hopper/applied_torque")
        if reads_all and not self.told_ready and (writes is None or writes.get_publisher_count()):
            self.told_ready = True
            ns = time.time_ns()
            self.pub_ready.publish(Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))

    def on_exit(self) -> None:
        """Take what is still on its way (:meth:`drain`), then finish the bag: summary,
        statistics, metadata.yaml."""
        self.drain()
        if self.losses.total():
            self.bag.custom_data[KEY] = self.losses.to_text()
            self.get_logger().warning(f"the bag lacks messages the recorder did not get in "
                                      f"time: {self.losses.summary()} (said in its custom_data "
                                      f"{KEY}; see history_depth)")
        self.bag.close()
        if self.repeats:
            self.get_logger().info(f"{self.repeats} repeated messages kept once")

    def drain(self) -> None:
        """Stopping: take what was published before the stop, topic by topic, and go on until
        every stream of the chain that still has a writer has answered the newest sensor
        sample, or ``drain_limit`` passes (said in the log and the bag). What the writers go on
        publishing meanwhile is not chased (a recorder that fell behind a live hardware driver
        would never catch it up) and not recorded, but for the chain's answers. Stop the
        recorder before the nodes it records: a writer that is gone repairs nothing
        (:func:`hopper_bag.drain.drain`)."""
        # the callback the loop calls (composed: it drops the DDS copy of a local message)
        takes = [(t, take_one(s, with_info=True), s.callback)
                 for t, s in zip(self.subs, self.hot_subscriptions)]
        late, left = drain(takes, self._late, time.time_ns(), self.drain_limit)
        if late or left:
            self.get_logger().warning(
                f"stopped after drain_limit = {self.drain_limit} s" + (
                    f" with {', '.join(late)} not answering the newest {self.chain[0][0]} "
                    "sample" if late else "") + (
                    f"; messages of {', '.join(left)} from before the stop were still "
                    "waiting" if left else ""))
        if left:
            self.bag.custom_data[UNFINISHED] = ", ".join(left)
        if "/hopper/sensors" in self.last:  # a plant that waits for its last report
            self.pub_progress.publish(deserialize_message(self.last["/hopper/sensors"],
                                                          LegSensors).header.stamp)

    def _late(self) -> list[str]:
        """The chain's streams that have not answered its first one's newest message."""
        chain = self.chain
        if len(chain) < 2:
            return []
        return behind(self._stamp(chain[0][0]), {t: self._stamp(t) for t, _ in chain[1:]},
                      {t: s.get_publisher_count() > self.local_writers.get(t, 0)
                       for t, s in chain[1:]})

    def _stamp(self, topic: str) -> int | None:
        """The header stamp [ns] of the newest message recorded on ``topic`` (None: none)."""
        data = self.last.get(topic)
        return None if data is None else self._stamp_of(topic, data)

    def on_message(self, topic: str, data: bytes, info: dict | None) -> None:
        """Serialized message -> bag, stamped with its receive time (a repeat of the last one on
        its topic, the same bytes, is counted, not written); ``info``, rmw's message info (None:
        a message of a node in this process), tells what was lost before it."""
        seq = None if info is None else info.get("publication_sequence_number")
        if seq and topic not in self.local_writers:
            skipped = self.losses.skipped(topic, seq)
            # sequence numbers are a writer's own: with two writers they say nothing
            if skipped and self.subs[topic].get_publisher_count() == 1:
                self._lost(topic, skipped, data)
        if self.last.get(topic) == data:
            self.repeats += 1
            return
        self.last[topic] = data
        self.bag.write(topic, data, time.time_ns())
        if topic == "/hopper/sensors":
            self.sensor_count += 1
            if self.sensor_count % PROGRESS_EVERY == 1:  # the first one too: the brake engages
                self.pub_progress.publish(deserialize_message(data, LegSensors).header.stamp)

    def _lost(self, topic: str, n: int, data: bytes) -> None:
        """``n`` messages of ``topic`` lost before ``data``: into the account, with the stamps
        of the recorded messages either side; said at once, then at most every LOST_EVERY s."""
        before = self.last.get(topic)
        stamped = hasattr(self.types[topic], "header")
        self.losses.add(topic, n, self._stamp(topic) if stamped and before else None,
                        self._stamp_of(topic, data) if stamped else None)
        now = time.monotonic()
        if now - self.told_lost >= LOST_EVERY:
            self.told_lost = now
            self.get_logger().warning(
                f"fell behind its writers: messages lost so far: {self.losses.summary()} "
                "(the host short of CPU time?)")

    def _stamp_of(self, topic: str, data: bytes) -> int:
        stamp = deserialize_message(data, self.types[topic]).header.stamp
        return stamp.sec * 1_000_000_000 + stamp.nanosec


def main(args: list[str] | None = None) -> None:
    spin(Recorder, args)  # Ctrl-C and SIGTERM both finish the bag (on_exit)
