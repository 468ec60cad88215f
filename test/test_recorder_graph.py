"""Record a run through the real graph; read it back with the independent rosbags library."""

import signal

import yaml
from hopper_msgs.msg import HopperState
from rclpy.qos import QoSProfile, ReliabilityPolicy

from graph_harness import Graph


def _record(tmp_path, seconds: float, kill_recorder: bool = False):
    from hopper_bringup.cli import default_config

    cfg = str(default_config())
    bag = tmp_path / "run1"
    g = Graph(tmp_path)
    truth = g.collect(HopperState, "/hopper/sim/truth",
                      QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    rec = g.start("hopper_bag", "recorder", "-p", f"output:={bag}")
    # the recorder must be listening before the plant starts stepping
    assert g.spin_until(lambda: g.rcl().count_subscribers("/hopper/sensors") >= 1, timeout=30)
    procs = [g.start("hopper_sim", "plant", "--params-file", cfg,
                     "-p", "wait_for_subscribers:=2")]  # estimator and recorder
    procs += [g.start("hopper_control", n, "--params-file", cfg) for n in
              ("estimator", "controller")]
    assert g.spin_until(lambda: truth and truth[-1].header.stamp.sec >= seconds, timeout=120)
    if kill_recorder:
        g.kill(rec)  # mid-run, no chance to finish the file
    for p in procs:  # the graph first, so that nothing more is published
        g.stop(p)
    return g, rec, bag


def test_recorded_bag_reads_back_with_rosbags_complete(tmp_path):
    from rosbags.highlevel import AnyReader

    g, rec, bag = _record(tmp_path, 3)
    try:
        rec.popen.send_signal(signal.SIGINT)
        rec.popen.wait(timeout=20)
        assert rec.popen.returncode == 0, rec.stderr()
    finally:
        g.close()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["ros_distro"] == "jazzy" and meta["relative_file_paths"] == ["run1_0.mcap"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    for t in meta["topics_with_message_count"]:
        assert t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    for source in ([bag], [bag / "run1_0.mcap"]):  # as a rosbag2 directory and as bare MCAP
        with AnyReader(source) as reader:
            seen: dict[str, int] = {}
            stamps = []
            for conn, _t, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)  # custom types from the bag itself
                seen[conn.topic] = seen.get(conn.topic, 0) + 1
                if conn.topic == "/hopper/sensors":
                    stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
                    assert 0.0 < msg.body_height < 1.0
        assert seen == {k: v for k, v in counts.items() if v}, (seen, counts)
        # nothing lost: every 1 ms sample from the first recorded to the last is there
        assert len(stamps) > 2500
        assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
    assert counts["/hopper/torque_command"] >= counts["/hopper/state"] - 5
    assert counts["/hopper/plant_info"] == 1 and counts["/hopper/hop_summary"] >= 3


def test_sigkilled_recording_is_repaired(tmp_path):
    import subprocess
    import sys

    from rosbags.highlevel import AnyReader

    g, rec, bag = _record(tmp_path, 3, kill_recorder=True)
    g.close()
    assert not (bag / "metadata.yaml").exists()
    out = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "bag", "repair", str(bag)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    with AnyReader([bag]) as reader:
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp
                  for c, _t, raw in reader.messages() if c.topic == "/hopper/sensors"]
    t = [s.sec + s.nanosec * 1e-9 for s in stamps]
    # everything up to the last finished chunk: at most about a second is lost
    assert t and t[-1] > 3.0 - 1.2, t[-1]
    assert all(abs((b - a) - 1e-3) < 1e-9 for a, b in zip(t, t[1:]))
    assert (bag / "run1_0.mcap.damaged").exists()
