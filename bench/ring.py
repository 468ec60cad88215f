"""Transport baseline: a ring of N rclpy processes passing std_msgs/Float64 (RELIABLE, depth 10).

Each member is served by the same loop as the hopper's nodes (``hopper_runtime.loop.HotLoop``: one
reused wait set instead of ``spin_once`` per message), so the ratio of the graph to this ring is
the cost of the hopper's own work and messages, not of the executor.

Run as ``python bench/ring.py N SECONDS [CPUS]``: prints laps per second of the ring (CPUS: pin
every member there, as ``./hopper run --cpus`` pins the control chain).
Process 0 starts the ring and counts laps; process i forwards /ring/i to /ring/i+1.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

from hopper_runtime.dds import local_range, use_profile


def member(i: int, n: int, seconds: float, cpus: str = "") -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    rclpy.init()
    node = rclpy.create_node(f"ring_{i}")
    if cpus:
        from hopper_runtime.sched import parse_cpus, pin_process

        pin_process(parse_cpus(cpus))
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Float64, f"/ring/m{(i + 1) % n}", qos)
    laps = [0]
    start = [None]

    def on_msg(m: Float64) -> None:
        if i == 0:
            laps[0] += 1
            if start[0] is None:
                start[0] = time.monotonic()
                laps[0] = 0
        pub.publish(m)

    from rclpy.executors import SingleThreadedExecutor

    from hopper_runtime.loop import HotLoop

    node.hot_subscriptions = [node.create_subscription(Float64, f"/ring/m{i}", on_msg, qos)]
    stop: list[int] = []
    node.create_timer(seconds + (1.0 if i == 0 else 5.0), lambda: stop.append(1))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    if i == 0:
        while node.count_subscribers("/ring/m1") == 0 or node.count_publishers("/ring/m0") == 0:
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        pub.publish(Float64(data=1.0))
    t_end = time.monotonic()
    HotLoop([node], executor).run(stop)
    if i == 0:
        t_end = time.monotonic()
        print(f"{laps[0] / (t_end - (start[0] or t_end) + 1e-9):.0f}")
    node.destroy_node()
    rclpy.try_shutdown()


def ring_rate(n: int, seconds: float, domain: int, cpus: str = "") -> float:
    """Laps per second of an n-process ring (each lap is n one-way messages)."""
    use_profile()  # the graph's transport (hopper_runtime/fastdds.xml), on this host only
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE=local_range())
    others = [subprocess.Popen([sys.executable, __file__, "member", str(i), str(n), str(seconds),
                                cpus], env=env) for i in range(1, n)]
    out = subprocess.run([sys.executable, __file__, "member", "0", str(n), str(seconds), cpus],
                         env=env, capture_output=True, text=True, timeout=seconds + 60)
    for p in others:
        p.kill()
        p.wait()
    return float(out.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    if sys.argv[1] == "member":
        member(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]),
               sys.argv[5] if len(sys.argv) > 5 else "")
    else:
        print(ring_rate(int(sys.argv[1]), float(sys.argv[2]), 77,
                        sys.argv[3] if len(sys.argv) > 3 else ""))
