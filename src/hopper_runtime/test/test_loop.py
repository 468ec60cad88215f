"""The hot loop with real rclpy nodes in this process: hot bytes delivered in order and exactly
once (in the process, and with an outside listener over DDS too), timers and services served,
the loop stopped by its flag."""

import os
import uuid

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from hopper_msgs.msg import TorqueCommand
from hopper_runtime.codecs import COMMAND, FRAME_ID
from hopper_runtime.dds import RANGE_ENV, local_range, use_profile
from hopper_runtime.loop import RCLPY_TESTED, HotLoop, HotPublisher, check_rclpy

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
N = 300


@pytest.fixture
def ctx():
    use_profile()  # the graph's DDS profile, and its range for this host only
    os.environ[RANGE_ENV] = local_range()
    context = Context()
    rclpy.init(context=context, domain_id=231)
    yield context
    context.try_shutdown()


def _topic() -> str:
    return f"/hot_loop_test_{os.getpid()}_{uuid.uuid4().hex[:8]}"


class Source(Node):
    """Publishes N commands as bytes, one per timer tick, then stops the loop when told."""

    def __init__(self, topic: str, context: Context) -> None:
        super().__init__("source", context=context)
        self.pub = HotPublisher(self.create_publisher(TorqueCommand, topic, QOS))
        self.sent = 0
        self.timer = self.create_timer(0.001, self.tick)
        self.create_service(Trigger, "~/ping", self.on_ping)
        self.pings = 0

    def tick(self) -> None:
        if self.sent < N:
            self.pub.publish(COMMAND.encode(0, self.sent, FRAME_ID.encode(), float(self.sent)))
            self.sent += 1

    def on_ping(self, _req, res):
        self.pings += 1
        res.success = True
        return res


class Sink(Node):
    """A node whose raw subscription is hot: the loop hands it the bytes."""

    def __init__(self, topic: str, context: Context) -> None:
        super().__init__("sink", context=context)
        self.got: list[int] = []
        self.hot_subscriptions = [self.create_subscription(TorqueCommand, topic, self.on_data,
                                                           QOS, raw=True)]

    def on_data(self, data: bytes) -> None:
        self.got.append(COMMAND.decode(data)[1])


def _serve(nodes, ctx, done, timeout=60.0):
    """Run the loop until done() or the timeout; returns whether done() came true."""
    import time

    executor = SingleThreadedExecutor(context=ctx)
    for n in nodes:
        executor.add_node(n)
    stop: list[int] = []
    end = time.monotonic() + timeout
    nodes[0].create_timer(0.005, lambda: (done() or time.monotonic() > end) and stop.append(1))
    HotLoop(nodes, executor).run(stop)
    executor.shutdown()
    return done()


def test_composed_nodes_get_every_sample_in_order_exactly_once_in_the_process(ctx):
    topic = _topic()
    src, sink = Source(topic, ctx), Sink(topic, ctx)
    assert _serve([src, sink], ctx, lambda: len(sink.got) >= N)
    assert sink.got == list(range(N))
    assert src.pub.local, "the loop did not route the publisher to the local subscription"


def test_with_an_outside_listener_the_bytes_go_to_dds_too_and_no_copy_is_taken_twice(ctx):
    topic = _topic()
    src, sink = Source(topic, ctx), Sink(topic, ctx)
    other = Context()  # another participant: outside this loop, as another process would be
    rclpy.init(context=other, domain_id=231)
    try:
        listener = rclpy.create_node("listener", context=other)
        heard: list[int] = []
        listener.create_subscription(TorqueCommand, topic, lambda m: heard.append(
            m.header.stamp.nanosec), QOS)
        side = SingleThreadedExecutor(context=other)
        side.add_node(listener)

        def done() -> bool:
            side.spin_once(timeout_sec=0.0)
            return len(sink.got) >= N and len(heard) >= N

        src.timer.cancel()  # nothing is sent before the listener is matched
        assert _serve([src, sink], ctx, lambda: src.pub.get_subscription_count() >= 2, 30)
        src.timer.reset()
        assert _serve([src, sink], ctx, done)
        for _ in range(50):  # what DDS still has in flight to the local reader is dropped
            side.spin_once(timeout_sec=0.01)
        assert sink.got == list(range(N))  # in order, none twice
        assert heard == list(range(N))
        listener.destroy_node()
    finally:
        other.try_shutdown()


def test_timers_and_services_are_served_beside_the_hot_path(ctx):
    topic = _topic()
    src, sink = Source(topic, ctx), Sink(topic, ctx)
    client_node = rclpy.create_node("client", context=ctx)
    client = client_node.create_client(Trigger, "/source/ping")
    futures = []

    def done() -> bool:
        if client.service_is_ready() and len(futures) < 3 and all(f.done() for f in futures):
            futures.append(client.call_async(Trigger.Request()))
        return len(futures) == 3 and all(f.done() for f in futures) and src.sent >= N

    assert _serve([src, sink, client_node], ctx, done)
    assert src.pings == 3 and all(f.result().success for f in futures)


def test_an_untested_rclpy_release_is_said_at_start_up(monkeypatch):
    import hopper_runtime.loop as loop

    said: list[str] = []

    class Logger:
        def warning(self, text: str) -> None:
            said.append(text)

    check_rclpy(Logger())
    assert said == []  # the pinned release
    monkeypatch.setattr(loop, "RCLPY_TESTED", ("0.0.",))
    check_rclpy(Logger())
    assert len(said) == 1 and "tested with rclpy 0.0.x" in said[0]
    assert RCLPY_TESTED == ("7.1.",)
