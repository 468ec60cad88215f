"""The live view: a Foxglove WebSocket client (the protocol spoken by hand, with `websockets`)
connects to `ros2 run hopper_bag view`, subscribes, and decodes the CDR it is sent."""

import json
import socket
import struct
import time

from graph_harness import Graph
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import MarkerArray
from websockets.sync.client import connect

from hopper_msgs.msg import LegSensors

SUBPROTOCOL = "foxglove.sdk.v1"  # the SDK server's name for the Foxglove WebSocket protocol
MESSAGE_DATA = 0x01  # binary opcode: subscription id (u32), log time (u64), payload


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _connect(port: int, deadline: float):
    while True:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                           open_timeout=2, max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _subscribers(g: Graph, topic: str) -> int:
    return len([i for i in g.rcl().get_subscriptions_info_by_topic(topic)
                if i.node_name == "view"])


def test_a_foxglove_client_subscribes_and_decodes_the_contract_and_the_markers(graph):
    from hopper_bringup.config import default_config
    from hopper_bringup.launcher import write_overrides

    cfg = str(default_config())
    port = _free_port()
    # realtime from a second file: a -p after --params-file does not beat the file's plant
    # section (the plant then ran lockstep, and sent its first sample again when the view's
    # reader matched late)
    realtime = str(write_overrides(graph.tmp, {"plant": {"timing_mode": "realtime"}}))
    graph.start("hopper_sim", "plant", "--params-file", cfg, "--params-file", realtime)
    graph.start("hopper_control", "estimator", "--params-file", cfg)
    graph.start("hopper_control", "controller", "--params-file", cfg)
    view = graph.start("hopper_bag", "view", "--params-file", cfg, "-p", f"port:={port}")
    deadline = time.monotonic() + 60
    with _connect(port, deadline) as ws:
        channels = {}
        while not {"/hopper/sensors", "/hopper/markers"} <= set(channels):
            msg = json.loads(ws.recv(timeout=30))
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        sensors, markers = channels["/hopper/sensors"], channels["/hopper/markers"]
        assert sensors["encoding"] == "cdr" and sensors["schemaEncoding"] == "ros2msg"
        assert sensors["schemaName"] == "hopper_msgs/msg/LegSensors"
        assert "MSG: std_msgs/Header" in sensors["schema"]
        assert markers["schemaName"] == "visualization_msgs/msg/MarkerArray"
        # nobody views yet: the view has not subscribed on the ROS side
        assert _subscribers(graph, "/hopper/sensors") == 0
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": sensors["id"]}, {"id": 2, "channelId": markers["id"]}]}))
        got = {1: [], 2: []}
        while (len(got[1]) < 200 or len(got[2]) < 5) and time.monotonic() < deadline:
            frame = ws.recv(timeout=30)
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                sub, _log_time = struct.unpack_from("<IQ", frame, 1)
                got[sub].append(frame[13:])
        samples = [deserialize_message(b, LegSensors) for b in got[1]]
        figures = [deserialize_message(b, MarkerArray) for b in got[2]]
        assert len(samples) >= 200 and len(figures) >= 5
        stamps = [s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in samples]
        bad = [(i, a, b) for i, (a, b) in enumerate(zip(stamps, stamps[1:])) if not b > a]
        assert not bad, (f"samples out of order (index, stamp, next) of {len(stamps)}: "
                         f"{bad[:5]}; first stamps {stamps[:8]}; plant's log: "
                         f"{graph.procs[0].stderr()[-1500:]}")
        assert all(0.3 < s.body_height < 1.5 for s in samples)
        for f in figures:
            assert [m.ns for m in f.markers] == ["hopper"] * 6
            assert {m.header.frame_id for m in f.markers} == {"world"}
        # while viewed, the view listens (this process learns of its reader by discovery,
        # which a loaded host has delayed past the 200 samples)
        assert graph.spin_until(lambda: _subscribers(graph, "/hopper/sensors") == 1, 10)
    graph.spin_until(lambda: _subscribers(graph, "/hopper/sensors") == 0, 10)
    assert _subscribers(graph, "/hopper/sensors") == 0, "the view kept listening"
    assert graph.stop(view) == 0, view.stderr()


def test_a_view_refuses_a_bad_parameter_by_name(graph):
    for args, why in ((["-p", "port:=70000"], "port: allowed range is [0, 65535]"),
                      (["-p", "port:=any"], "port: an integer is required"),
                      (["-p", "topics:=['/nope']"], "topics: unknown ['/nope']; allowed: ")):
        bad = graph.start("hopper_bag", "view", *args, expect=2)
        assert bad.popen.wait(timeout=60) == 2, bad.stderr()
        assert f"bad parameter: {why}" in bad.stderr() and "Traceback" not in bad.stderr(), \
            bad.stderr()
