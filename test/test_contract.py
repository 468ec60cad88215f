"""The message contract: every type serializes, and crosses processes over real DDS."""

import math
import subprocess
import sys
import textwrap

import pytest
from contract_samples import SAMPLES, build
from rclpy.serialization import deserialize_message, serialize_message

from hopper_msgs.msg import HopperState, PhaseEvent, PlantInfo


def _same(a, b):
    for k in SAMPLES[type(a)]:
        va, vb = getattr(a, k), getattr(b, k)
        if isinstance(va, float) and math.isnan(va):
            assert math.isnan(vb)
        else:
            assert list(va) == list(vb) if not isinstance(va, (int, float, str)) else va == vb
    assert (a.header.stamp.sec, a.header.stamp.nanosec) == (b.header.stamp.sec,
                                                            b.header.stamp.nanosec)


def _typestore():
    """rosbags' own CDR codec, built from the installed .msg files (no rclpy in it)."""
    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    share = __import__("pathlib").Path(get_package_share_directory("hopper_msgs")) / "msg"
    types = {}
    for path in sorted(share.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"hopper_msgs/msg/{path.stem}"))
    store.register(types)
    return store


@pytest.mark.parametrize("msg_type", list(SAMPLES), ids=lambda t: t.__name__)
def test_rclpy_bytes_are_the_wire_form_an_independent_codec_reads_and_writes(msg_type):
    """What rclpy writes, rosbags (its own CDR implementation, from the .msg files) reads field
    for field, and what rosbags writes from those values rclpy reads back the same: the
    contract other tools (rosbag readers, Foxglove) see. (Not byte for byte: CDR leaves the
    alignment padding undefined, and rclpy's writer leaves whatever was in its buffer.)"""
    store = _typestore()
    name = f"hopper_msgs/msg/{msg_type.__name__}"
    msg = build(msg_type)
    data = serialize_message(msg)
    other = store.deserialize_cdr(data, name)
    for k, v in SAMPLES[msg_type].items():
        got = getattr(other, k)
        if isinstance(v, float) and math.isnan(v):
            assert math.isnan(got), k
        else:
            assert (list(got) if isinstance(v, list) else got) == v, k
    assert (other.header.stamp.sec, other.header.stamp.nanosec) == (12, 345_000_000)
    back = bytes(store.serialize_cdr(other, name))
    assert len(back) == len(data)
    _same(msg, deserialize_message(back, msg_type))


def test_constants_in_the_messages():
    assert (HopperState.FLIGHT, HopperState.STANCE) == (0, 1)
    assert (PhaseEvent.TOUCHDOWN, PhaseEvent.BOTTOM, PhaseEvent.LIFTOFF, PhaseEvent.APEX) == (
        0, 1, 2, 3)
    assert (PlantInfo.SIMULATION, PlantInfo.HARDWARE) == ("simulation", "hardware")


def test_every_type_crosses_two_processes(graph, tmp_path):
    """A child process publishes one of each type; this process receives them over DDS."""
    received = {t: graph.collect(t, f"/contract/{t.__name__}") for t in SAMPLES}
    script = tmp_path / "pub.py"
    script.write_text(textwrap.dedent(f"""
        import time, rclpy, sys
        sys.path.insert(0, {str(__import__("pathlib").Path(__file__).parent)!r})
        from contract_samples import SAMPLES, build
        from rclpy.duration import Duration
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        rclpy.init()
        node = rclpy.create_node("contract_pub")
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        pubs = {{t: node.create_publisher(t, "/contract/" + t.__name__, qos) for t in SAMPLES}}
        end = time.time() + 20
        while time.time() < end:
            if all(p.get_subscription_count() > 0 for p in pubs.values()):
                break
            time.sleep(0.05)
        for t, p in pubs.items():
            p.publish(build(t))
        for p in pubs.values():  # reliable: delivered before the process goes
            assert p.wait_for_all_acked(Duration(seconds=20))
        node.destroy_node(); rclpy.shutdown()
    """))
    child = subprocess.Popen([sys.executable, str(script)], env=graph.env)
    try:
        assert graph.spin_until(lambda: all(received.values()), timeout=30), {
            t.__name__: len(v) for t, v in received.items()}
    finally:
        child.wait(timeout=30)
    assert child.returncode == 0
    for t, msgs in received.items():
        _same(build(t), msgs[0])
