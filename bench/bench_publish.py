"""What the hardware driver's publishing of one 1 kHz sample costs, as message objects and as
the CDR bytes of ``hopper_runtime.wire`` (run: python bench/bench_publish.py [samples]).

One sample is what the driver node publishes per device cycle: LegSensors, AppliedTorque and,
as message objects, a JointState (with bytes, the JointState only while someone reads it:
nobody here). A second node in the process reads sensors and applied torque, so that both
writers have a matched reader. Interleaved rounds, medians; prints the ratio.
"""

from __future__ import annotations

import math
import statistics
import sys
import time


def main() -> None:
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    from hopper_msgs.msg import AppliedTorque, LegSensors
    from hopper_runtime import codecs as rc
    from hopper_runtime.node import STREAM_QOS
    from hopper_runtime.wire import split_ns

    n = int(sys.argv[1]) if len(sys.argv) > 1 else 3000
    rclpy.init()
    node = rclpy.create_node("bench_publish")
    sensors = node.create_publisher(LegSensors, "/hopper/sensors", STREAM_QOS)
    joints = node.create_publisher(JointState, "/joint_states", STREAM_QOS)
    applied = node.create_publisher(AppliedTorque, "/hopper/applied_torque", STREAM_QOS)
    reader = rclpy.create_node("bench_publish_reader")
    for kind, topic in ((LegSensors, "/hopper/sensors"),
                        (AppliedTorque, "/hopper/applied_torque")):
        reader.create_subscription(kind, topic, lambda _d: None, STREAM_QOS, raw=True)
    end = time.monotonic() + 5.0
    while (sensors.get_subscription_count() < 1 or applied.get_subscription_count() < 1) \
            and time.monotonic() < end:
        rclpy.spin_once(reader, timeout_sec=0.05)
    frame = rc.FRAME_ID.encode()
    z, p, omega, tau, cmd, zdot, pdot = 0.7, 0.01, 3.0, 0.5, 0.6, 0.1, 0.2

    def objects(ns: int) -> None:
        hdr = Header(stamp=rc.stamp_from_ns(ns), frame_id=rc.FRAME_ID)
        sensors.publish(LegSensors(header=hdr, body_height=z, actuator_length=p,
                                   motor_velocity=omega, leg_length=math.nan,
                                   motor_torque=tau, commanded_torque=cmd))
        joints.publish(JointState(header=hdr, name=["body_height", "actuator"],
                                  position=[z, p], velocity=[zdot, pdot], effort=[0.0, tau]))
        applied.publish(AppliedTorque(header=Header(stamp=rc.stamp_from_ns(ns),
                                                    frame_id=rc.FRAME_ID), torque=tau))

    def cdr_bytes(ns: int) -> None:
        sec, nanosec = split_ns(ns)
        sensors.publish(rc.SENSORS.encode(sec, nanosec, frame, z, p, omega, math.nan, tau, cmd))
        if joints.get_subscription_count():
            joints.publish(JointState())
        applied.publish(rc.APPLIED.encode(sec, nanosec, frame, tau))

    times: dict[str, list[float]] = {"message objects": [], "CDR bytes": []}
    for _ in range(3):
        for name, publish in (("message objects", objects), ("CDR bytes", cdr_bytes)):
            t0 = time.perf_counter()
            for k in range(n):
                publish(k * 1_000_000)
                if k % 300 == 0:
                    rclpy.spin_once(reader, timeout_sec=0.0)  # the reader's queue drained
            times[name].append((time.perf_counter() - t0) / n * 1e6)
    med = {k: statistics.median(v) for k, v in times.items()}
    for name, v in times.items():
        print(f"{name}: {med[name]:.1f} us a sample (rounds: "
              f"{', '.join(f'{x:.1f}' for x in v)})")
    print(f"message objects / CDR bytes: {med['message objects'] / med['CDR bytes']:.2f}x")
    node.destroy_node()
    reader.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
