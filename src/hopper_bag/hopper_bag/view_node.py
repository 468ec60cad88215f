"""``ros2 run hopper_bag view --ros-args -p port:=8765``: a live view of the graph for Foxglove
without a ROS install on the viewing side. A Foxglove WebSocket server (the ``foxglove-sdk``
package) advertises the contract topics with their ``ros2msg`` schemas and forwards each
message's CDR bytes as they arrive; open ``ws://HOST:PORT`` in Foxglove (Open connection ->
Foxglove WebSocket) and load ``docs/foxglove-layout.json``.

A topic is subscribed on the ROS side only while a client subscribes to its channel, so the
view costs the graph nothing while nobody looks; its messages are taken serialized and logged as
they are (the receive time is the log time). A viewer that cannot keep up loses samples of
its own, never the graph's: the subscriptions keep the last 100 messages.
"""

from __future__ import annotations

import threading
import time

import foxglove
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hopper_bag.msgdef import message_definition, msg_class
from hopper_bag.recording import DEFAULT_TOPICS, LATCHED
from hopper_runtime.node import declare, fail, spin

DEFAULT_VIEW_TOPICS = [t for t, _ in DEFAULT_TOPICS if t != "/clock"]


class View(Node):
    def __init__(self, **options) -> None:
        super().__init__("view", **options)
        known = dict(DEFAULT_TOPICS)
        try:
            port = declare(self, "port", 8765, "WebSocket port of the Foxglove server (0: any "
                           "free)", 0, 65535)
            host = declare(self, "host", "127.0.0.1", "address the server listens on "
                           "(0.0.0.0: every interface)")
            topics = declare(self, "topics", DEFAULT_VIEW_TOPICS, "topics offered to viewers")
            unknown = [t for t in topics if t not in known]
            if unknown:
                raise ValueError(f"topics: unknown {unknown}; allowed: {', '.join(known)}")
        except ValueError as exc:
            fail(self, exc)
        self.viewers = Viewers()
        try:
            self.server = foxglove.start_server(name="hopper", host=host, port=port,
                                                server_listener=self.viewers)
        except Exception as exc:
            self.get_logger().fatal(f"Foxglove server on {host}:{port}: {exc}")
            raise SystemExit(2) from exc
        self.channels = {topic: foxglove.Channel(
            topic, message_encoding="cdr", schema=foxglove.Schema(
                name=known[topic], encoding="ros2msg",
                data=message_definition(known[topic]).encode())) for topic in topics}
        self.types = {topic: msg_class(known[topic]) for topic in topics}
        self.subscriptions_by_topic: dict = {}
        self.create_timer(0.1, self.follow_viewers)  # the executor's thread creates entities
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.server.port} "
                               f"with {len(topics)} topics")

    def follow_viewers(self) -> None:
        """Subscribe the topics that some client views, unsubscribe the others."""
        wanted = self.viewers.topics() & set(self.channels)
        for topic in set(self.subscriptions_by_topic) - wanted:
            self.destroy_subscription(self.subscriptions_by_topic.pop(topic))
        for topic in wanted - set(self.subscriptions_by_topic):
            channel = self.channels[topic]
            qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if topic in LATCHED
                             else DurabilityPolicy.VOLATILE)
            self.subscriptions_by_topic[topic] = self.create_subscription(
                self.types[topic], topic,
                lambda data, channel=channel: channel.log(data, log_time=time.time_ns()),
                qos, raw=True)

    def on_exit(self) -> None:
        self.server.stop()


class Viewers(foxglove.ServerListener):
    """The Foxglove server's listener: which topics its clients subscribe to (called from the
    server's own thread; read by the node's timer)."""

    def __init__(self) -> None:
        super().__init__()
        self._lock = threading.Lock()
        self._count: dict[str, int] = {}

    def on_subscribe(self, _client, channel) -> None:
        with self._lock:
            self._count[channel.topic] = self._count.get(channel.topic, 0) + 1

    def on_unsubscribe(self, _client, channel) -> None:
        with self._lock:
            self._count[channel.topic] = max(0, self._count.get(channel.topic, 0) - 1)

    def topics(self) -> set[str]:
        with self._lock:
            return {t for t, n in self._count.items() if n > 0}


def main(args: list[str] | None = None) -> None:
    spin(View, args)
