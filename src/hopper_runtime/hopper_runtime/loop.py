"""The nodes' main loop: one or several rclpy nodes in one process, the hot path served outside
the executor, and in-process delivery of the hot path's bytes between composed nodes.

rclpy's ``SingleThreadedExecutor.spin_once`` rebuilds its wait set and runs a generator and a
task for every message (measured here: a three-process ring at 600-700 laps/s through it,
1,300-3,300 laps/s with one reused wait set). :class:`HotLoop` keeps one wait set holding the
nodes' subscriptions, timers, services and clients; messages of the *hot* subscriptions (a
node lists them in ``hot_subscriptions``) are taken and handed to their callbacks directly, in
arrival order, and so are due timers (plain functions here). A ready service (parameter
requests, reset, pause), client or other topic goes to ``executor.spin_once(0)``, and so, every
``SERVICE_PERIOD``, do the waitables (QoS events: liveliness). ``spin_once`` costs about 0.4 ms
here. Entities are taken as they are once the nodes are built: a node served by this loop
creates none later.

Composed nodes (several in one process, as in a ROS 2 component container) hand each other the
hot path's CDR bytes in the process, the way rclcpp's intra-process communication does: a
:class:`HotPublisher` whose topic has raw hot subscriptions in the same process queues its bytes
for them, and the loop runs the queue in order before it looks at DDS again. The bytes go to DDS
too while anything outside the process subscribes (a recorder of its own, ``ros2 topic echo``),
and the local subscriptions then drop their DDS copy of what they already had. The graph, the
topics and the bytes are the same as with separate processes; only the path differs.

It relies on rclpy internals (the C extension's ``WaitSet``, entity handles and
``take_message``) of the rclpy release pinned in requirements.lock; :func:`check_rclpy` says
so at start-up when another release is installed.
"""

from __future__ import annotations

import time
from collections import deque
from contextlib import ExitStack

SERVICE_PERIOD = 0.5  # s: waitables (QoS events) are served at least this often
LOCAL_BATCH = 32  # in-process deliveries between two looks at DDS (timers, services, events)
RCLPY_TESTED = ("7.1.",)  # rclpy releases whose internals this loop was written against


def check_rclpy(logger) -> None:
    """Warn when the installed rclpy is not a release this loop was tested with."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        have = version("ros-jazzy-rclpy")
    except PackageNotFoundError:
        try:
            have = version("rclpy")
        except PackageNotFoundError:
            return  # a source build (a full ROS install): its version is the distribution's
    if not have.startswith(RCLPY_TESTED):
        logger.warning(f"rclpy {have}: the hot loop was tested with rclpy "
                       f"{', '.join(v + 'x' for v in RCLPY_TESTED)} (it uses rclpy internals)")


class HotPublisher:
    """A publisher of CDR bytes on the hot path. Alone in its process it is the plain rclpy
    publisher; among composed nodes :class:`HotLoop` gives it the local subscriptions."""

    def __init__(self, publisher) -> None:
        self.publisher = publisher
        self.topic_name = publisher.topic_name
        self.local: list = []  # (deliver, target) of the raw hot subscriptions in-process
        self._count = publisher.get_subscription_count

    def publish(self, data: bytes) -> None:
        if not self.local:
            self.publisher.publish(data)
            return
        outside = self._count() > len(self.local)
        for deliver, target in self.local:
            deliver(target, data, outside)
        if outside:
            self.publisher.publish(data)

    def get_subscription_count(self) -> int:
        return self._count()


class HotLoop:
    """Serve ``nodes`` (built, in one context) until ``stop`` is non-empty or their context
    shuts down."""

    def __init__(self, nodes: list, executor) -> None:
        self.nodes = nodes
        self.executor = executor
        self.subs = [s for n in nodes for s in n.subscriptions]
        self.timers = [t for n in nodes for t in n.timers]
        self.services = [s for n in nodes for s in n.services]
        self.clients = [c for n in nodes for c in n.clients]
        self.guards = [g for n in nodes for g in n.guards]  # woken from other threads
        self.hot = [s for n in nodes for s in getattr(n, "hot_subscriptions", ())]
        # callbacks that take the message info too (rclpy tells them by their signature): a
        # recorder reads the writer's sequence numbers from it; in-process deliveries have none
        self.with_info = {s for s in self.hot
                          if s._callback_type is s.CallbackType.WithMessageInfo}
        self.queue: deque = deque()  # (callback, data) delivered in the process, in order
        self._route()

    def _route(self) -> None:
        """Give every hot publisher the raw hot subscriptions of its topic in this process. Such
        a subscription's callback for DDS drops the copies of what it had in the process (the
        executor calls it too, for messages it happens to take)."""
        by_topic: dict[str, list] = {}
        for sub in self.hot:
            if sub.raw:
                by_topic.setdefault(sub.topic_name, []).append(sub)
        local = {}
        for sub in (s for subs in by_topic.values() for s in subs):
            echoes: deque = deque(maxlen=10_000)  # bytes it had here and will get from DDS
            if sub in self.with_info:
                local[sub] = (lambda data, cb=sub.callback: cb(data, None), echoes)
                sub.callback = self._from_dds_with_info(sub.callback, echoes)
            else:
                local[sub] = (sub.callback, echoes)
                sub.callback = self._from_dds(sub.callback, echoes)
        writers: dict[str, int] = {}
        for node in self.nodes:
            for pub in vars(node).values():
                if isinstance(pub, HotPublisher):
                    pub.local = [(self._deliver, local[s]) for s in by_topic.get(pub.topic_name,
                                                                                 [])]
                    writers[pub.topic_name] = writers.get(pub.topic_name, 0) + 1
        for node in self.nodes:  # a node that asks is told the hot writers in its process
            if hasattr(node, "local_writers"):
                node.local_writers = writers

    @staticmethod
    def _had(echoes: deque, data: bytes) -> bool:
        """Whether ``data`` came in the process already (its DDS copy is dropped)."""
        if echoes and data in echoes:
            # DDS delivers one writer's samples in order: a copy that was skipped (sent before
            # this reader matched the writer) will not come any more
            while echoes.popleft() != data:
                pass
            return True
        return False

    @classmethod
    def _from_dds(cls, callback, echoes: deque):
        def take(data: bytes) -> None:
            if not cls._had(echoes, data):
                callback(data)
        return take

    @classmethod
    def _from_dds_with_info(cls, callback, echoes: deque):
        def take(data: bytes, info) -> None:
            if not cls._had(echoes, data):
                callback(data, info)
        return take

    def _deliver(self, target: tuple, data: bytes, echoed: bool) -> None:
        callback, echoes = target
        self.queue.append((callback, data))
        if echoed:
            echoes.append(data)

    def _take(self, sub) -> None:
        with_info = sub in self.with_info
        while True:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return
            if with_info:
                sub.callback(taken[0], taken[1])
            else:
                sub.callback(taken[0])

    def run(self, stop: list) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        hot_ptr = {}
        queue = self.queue
        with ExitStack() as stack:
            for ent in [*self.subs, *self.timers, *self.services, *self.clients, *self.guards]:
                stack.enter_context(ent.handle)
            ctx = self.nodes[0].context
            stack.enter_context(ctx.handle)
            for s in self.hot:
                hot_ptr[s.handle.pointer] = s
            timer_ptr = {t.handle.pointer: t for t in self.timers}
            guard_ptr = {g.handle.pointer: g for g in self.guards}
            ws = _rclpy.WaitSet(len(self.subs), len(self.guards), len(self.timers),
                                len(self.clients), len(self.services), 0, ctx.handle)
            last_service = time.monotonic()
            while not stop and ctx.ok():  # the nodes' context, not the default one
                for _ in range(LOCAL_BATCH):
                    if not queue:
                        break
                    callback, data = queue.popleft()
                    callback(data)
                ws.clear_entities()
                for s in self.subs:
                    ws.add_subscription(s.handle)
                for t in self.timers:
                    ws.add_timer(t.handle)
                for c in self.clients:
                    ws.add_client(c.handle)
                for v in self.services:
                    ws.add_service(v.handle)
                for g in self.guards:
                    ws.add_guard_condition(g.handle)
                ws.wait(0 if queue else 20_000_000)  # ns
                for ptr in ws.get_ready_entities("guard_condition"):
                    guard_ptr[ptr].callback()
                ready = ws.get_ready_entities("subscription")
                other = len(ready) > 0 and any(p not in hot_ptr for p in ready)
                for ptr in ready:
                    sub = hot_ptr.get(ptr)
                    if sub is not None:
                        self._take(sub)
                for ptr in ws.get_ready_entities("timer"):
                    tmr = timer_ptr[ptr]
                    tmr.handle.call_timer()
                    tmr.callback()
                other = (other or len(ws.get_ready_entities("service")) > 0
                         or len(ws.get_ready_entities("client")) > 0)
                now = time.monotonic()
                if other or now - last_service > SERVICE_PERIOD:
                    self.executor.spin_once(timeout_sec=0.0)
                    last_service = now
