"""Recorder benchmark: CPU per 1,000 messages/s and the largest sustained rate with zero loss.

A publisher process sends /hopper/sensors (LegSensors, stamps numbered 0..N-1) at a set rate for a
few seconds; the recorder process writes them to a bag; the bag is read back and counted.
CPU is the recorder's user+system time from /proc over the publishing window.
Run: python bench/bench_recorder.py [seconds_per_rate]
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
from graph_harness import executable, unique_domain

from hopper_runtime.dds import local_range

PUBLISHER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from hopper_msgs.msg import LegSensors
    rate, seconds = float(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("bench_pub")
    pub = node.create_publisher(LegSensors, "/hopper/sensors",
                                QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(1.0)
    n = int(rate * seconds)
    msg = LegSensors()
    t0 = time.perf_counter()
    for i in range(n):
        msg.header.stamp.sec, msg.header.stamp.nanosec = i // 1000000, (i % 1000000) * 1000
        pub.publish(msg)
        lag = t0 + (i + 1) / rate - time.perf_counter()
        if lag > 0:
            time.sleep(lag)
    print(n, time.perf_counter() - t0, flush=True)
    time.sleep(1.0)
""")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(rate: float, seconds: float) -> tuple[int, int, float, float]:
    """(published, recorded, achieved rate, recorder CPU fraction)."""
    from rosbags.highlevel import AnyReader

    tmp = Path(tempfile.mkdtemp(prefix="hopper-recbench-"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(unique_domain()),
               ROS_AUTOMATIC_DISCOVERY_RANGE=local_range())
    rec = subprocess.Popen([str(executable("hopper_bag", "recorder")), "--ros-args", "-p",
                            f"output:={tmp / 'bag'}", "-p", "topics:=['/hopper/sensors']"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    (tmp / "pub.py").write_text(PUBLISHER)
    pub = subprocess.Popen([sys.executable, str(tmp / "pub.py"), str(rate), str(seconds)],
                           env=env, stdout=subprocess.PIPE, text=True)
    time.sleep(0.5)
    c0, w0 = cpu_seconds(rec.pid), time.monotonic()
    out, _ = pub.communicate(timeout=seconds + 60)
    c1, w1 = cpu_seconds(rec.pid), time.monotonic()
    rec.send_signal(signal.SIGINT)
    rec.wait(timeout=30)
    published, elapsed = out.split()
    with AnyReader([tmp / "bag"]) as reader:
        recorded = sum(1 for _ in reader.messages())
    return int(published), recorded, int(published) / float(elapsed), (c1 - c0) / (w1 - w0)


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 4.0
    best = 0.0
    per_k = None
    for rate in (1000, 2000, 5000, 10000, 20000):
        pub, rec, achieved, cpu = run(rate, seconds)
        lost = pub - rec
        print(f"rate {rate:6d}/s (achieved {achieved:7.0f}/s): {pub} published, {rec} recorded, "
              f"{lost} lost; recorder CPU {cpu * 100:5.1f} % of a core")
        if rate == 1000:
            per_k = cpu / (achieved / 1000)
        if lost == 0:
            best = max(best, achieved)
    print(f"recorder CPU per 1,000 messages/s: {per_k * 100:.1f} % of a core (at 1,000/s)")
    print(f"largest sustained rate with zero loss: {best:.0f} messages/s")


if __name__ == "__main__":
    main()
