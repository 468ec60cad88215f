"""Record a run through the real graph; read it back with the independent rosbags library."""

import json
import signal

import numpy as np
import pytest
import yaml
from graph_harness import Graph, made_once
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hopper_msgs.msg import HopperState


def _record(tmp_path, seconds: float, kill_recorder: bool = False):
    from hopper_bringup.config import default_config

    cfg = str(default_config())
    bag = tmp_path / "run1"
    g = Graph(tmp_path)
    truth = g.collect(HopperState, "/hopper/sim/truth",
                      QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    rec = g.start("hopper_bag", "recorder", "-p", f"output:={bag}")
    # the recorder must be listening before the plant starts stepping
    assert g.spin_until(lambda: g.rcl().count_subscribers("/hopper/sensors") >= 1, timeout=30)
    procs = [g.start("hopper_sim", "plant", "--params-file", cfg,  # estimator and recorder
                     "-p", "wait_for_subscribers:=2", "-p", "wait_for_recorder:=true")]
    procs += [g.start("hopper_control", n, "--params-file", cfg,  # the next node and the
                      "-p", "wait_for_subscribers:=2") for n in ("estimator", "controller")]
    assert g.spin_until(lambda: truth and truth[-1].header.stamp.sec >= seconds, timeout=120)
    if kill_recorder:
        g.kill(rec)  # mid-run, no chance to finish the file
        # each node's exit waits its 3 s for the dead recorder's readers to acknowledge (they
        # stay matched until its participant's lease ends): all at once, not one after another
        g.stop_all(procs)
    for p in procs:  # the graph first, so that nothing more is published
        g.stop(p)
    return g, rec, bag


def _record_and_stop(tmp) -> None:
    g, rec, _ = _record(tmp, 4)
    try:
        rec.popen.send_signal(signal.SIGTERM)
        rec.popen.wait(timeout=20)
        assert rec.popen.returncode == 0, rec.stderr()
    finally:
        g.close()


@pytest.fixture(scope="module")
def recorded_bag(tmp_path_factory):
    """A 4 s run through the real graph, recorded, the recorder stopped with SIGTERM (once for
    the run: the tests only read it)."""
    return made_once(tmp_path_factory, "recorded", _record_and_stop) / "run1"


def test_recorded_bag_reads_back_with_rosbags_complete(recorded_bag):
    from rosbags.highlevel import AnyReader

    bag = recorded_bag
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
            chain: dict[str, list[int]] = {t: [] for t in (
                "/hopper/sensors", "/hopper/state", "/hopper/torque_command")}
            for conn, _t, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)  # custom types from the bag itself
                seen[conn.topic] = seen.get(conn.topic, 0) + 1
                if conn.topic in chain:
                    chain[conn.topic].append(msg.header.stamp.sec * 10**9
                                             + msg.header.stamp.nanosec)
                if conn.topic == "/hopper/sensors":
                    assert 0.0 < msg.body_height < 1.0
            stamps = chain["/hopper/sensors"]
        assert seen == {k: v for k, v in counts.items() if v}, (seen, counts)
        # nothing lost: every 1 ms sample from the first recorded to the last is there
        assert len(stamps) > 3500
        assert all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:]))
    # one message per sample on every 1 kHz stream of the plant, to the last: a stopping node
    # waits for the busy recorder to acknowledge before its writers go
    n_s = counts["/hopper/sensors"]
    for topic in ("/hopper/sim/truth", "/joint_states", "/clock"):
        assert counts[topic] == n_s, (topic, counts[topic], n_s)
    # the chain answers every sample from the very first (its first answer waits until the
    # recorder listens), but perhaps the last, in flight when the graph stopped
    assert stamps[0] == 0
    for topic in ("/hopper/state", "/hopper/torque_command"):
        answers = chain[topic]
        assert len(stamps) - 1 <= len(answers) and answers == stamps[:len(answers)], (
            topic, len(answers), len(stamps), sorted(set(stamps) - set(answers))[:5])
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
    gaps = [(a, b) for a, b in zip(t, t[1:]) if abs((b - a) - 1e-3) > 1e-9]
    assert not gaps, gaps[:5]
    damaged = bag / "run1_0.mcap.damaged"
    assert damaged.exists()
    # repaired, the bag is complete: a second repair leaves it, and the original, as they are
    before = {f.name: f.read_bytes() for f in bag.iterdir()}
    again = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "bag", "repair",
                            str(bag / "run1_0.mcap")], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 0 and "complete" in again.stdout, (again.stdout, again.stderr)
    assert {f.name: f.read_bytes() for f in bag.iterdir()} == before


def test_analyze_recomputes_hops_that_agree_with_truth(recorded_bag, tmp_path):
    import subprocess
    import sys

    out = tmp_path / "an"
    res = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "analyze",
                          str(recorded_bag), "--out", str(out)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr
    for name in ("hops.csv", "hops_truth.csv", "index.html", "height_actuator.png",
                 "energy.png", "torque.png", "power.png", "energy_per_stance.png",
                 "elastic_energy.png", "torque_speed.png", "return_map.png"):
        assert (out / name).stat().st_size > 500, name
    sens = np.genfromtxt(out / "hops.csv", delimiter=",", names=True)
    true = np.genfromtxt(out / "hops_truth.csv", delimiter=",", names=True)
    n = min(len(sens), len(true))
    assert n >= 6
    # within the sensor model's accuracy (25 um encoder on z, 1 ms samples)
    assert np.max(np.abs(sens["apex_height"][:n] - true["apex_height"][:n])) < 2e-4
    assert np.max(np.abs(sens["stance_duration"][:n] - true["stance_duration"][:n])) <= 2.5e-3
    assert np.max(np.abs(sens["touchdown_velocity"][:n] - true["touchdown_velocity"][:n])) < 0.02
    assert np.max(np.abs(sens["liftoff_velocity"][:n] - true["liftoff_velocity"][:n])) < 0.02
    assert np.allclose(sens["motor_energy"][:n], true["motor_energy"][:n], rtol=0.03)
    assert set(sens["gaps"]) == {0}  # a complete bag: no hop flagged
    assert "against the controller's summaries" in res.stdout


def test_analyze_flags_the_hops_of_a_bag_that_lost_samples(recorded_bag, tmp_path):
    """Five sensor samples cut from the recorded bag: one gap, one hop flagged, a warning."""
    import subprocess
    import sys

    from mcap.reader import make_reader

    from hopper_bag.writer import BagWriter

    cut = tmp_path / "cut"
    w = BagWriter(cut)
    n = 0
    with open(next(recorded_bag.glob("*.mcap")), "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=True):
            w.add_topic(channel.topic, schema.name)
            if channel.topic == "/hopper/sensors":
                n += 1
                if 2000 <= n < 2005:
                    continue
            w.write(channel.topic, message.data, message.log_time)
    w.close()
    out = tmp_path / "an"
    res = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "analyze", str(cut),
                          "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "lost sensor samples in 1 places" in res.stderr, res.stderr
    hops = np.genfromtxt(out / "hops.csv", delimiter=",", names=True)
    assert list(hops["gaps"]).count(1) == 1 and set(hops["gaps"]) == {0, 1}


def test_analyze_says_what_a_bag_lacks(tmp_path):
    import subprocess
    import sys

    from hopper_bag.writer import BagWriter

    bag = tmp_path / "empty"
    w = BagWriter(bag)
    w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    w.close()
    res = subprocess.run([sys.executable, "-m", "hopper_bringup.cli", "analyze", str(bag)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "no /hopper/sensors messages" in res.stderr


def test_a_stalled_recorder_holds_the_lockstep_plant_and_loses_nothing(tmp_path):
    """The recorder frozen (SIGSTOP) for longer than the writers' 1 s of history: the lockstep
    plant holds within its record_max_lag (0.25 s) and the bag has every sample."""
    import os

    from diagnostic_msgs.msg import DiagnosticArray
    from rosbags.highlevel import AnyReader

    from hopper_bringup.config import default_config

    cfg = str(default_config())
    bag = tmp_path / "stalled"
    g = Graph(tmp_path)
    try:
        truth = g.collect(HopperState, "/hopper/sim/truth")
        diags = g.collect(DiagnosticArray, "/diagnostics")
        rec = g.start("hopper_bag", "recorder", "-p", f"output:={bag}")
        assert g.spin_until(lambda: g.rcl().count_subscribers("/hopper/sensors") >= 1, 30)
        procs = [g.start("hopper_sim", "plant", "--params-file", cfg,
                         "-p", "wait_for_subscribers:=2", "-p", "wait_for_recorder:=true")]
        procs += [g.start("hopper_control", n, "--params-file", cfg,
                          "-p", "wait_for_subscribers:=2") for n in ("estimator", "controller")]

        def sim_t() -> float:
            return truth[-1].header.stamp.sec + truth[-1].header.stamp.nanosec * 1e-9 \
                if truth else 0.0

        assert g.spin_until(lambda: sim_t() >= 1.0, timeout=120)
        os.killpg(rec.popen.pid, signal.SIGSTOP)
        t_frozen = sim_t()

        def holds() -> int:
            return max([int(kv.value) for d in diags for s in d.status
                        if s.name == "hopper/plant" for kv in s.values
                        if kv.key == "recorder_holds"] or [0])

        # frozen until the plant says it holds (its 1 Hz report), however slow the machine
        def reports() -> int:
            return sum(1 for d in diags for s in d.status if s.name == "hopper/plant")

        assert g.spin_until(lambda: holds() >= 1, timeout=60), "the plant never held"
        n = reports()  # held: sample time stands still until the next report and after
        assert g.spin_until(lambda: reports() > n, timeout=30)
        t_thawed = sim_t()
        os.killpg(rec.popen.pid, signal.SIGCONT)
        assert t_thawed - t_frozen < 0.25 + 0.15, (t_frozen, t_thawed)
        assert g.spin_until(lambda: sim_t() >= t_thawed + 1.0, timeout=60)
        n = reports()
        for p in procs:
            g.stop(p)
        rec.popen.send_signal(signal.SIGTERM)
        rec.popen.wait(timeout=20)
        assert rec.popen.returncode == 0
        # the plant's last word: it reports its counters once more as it stops
        assert g.spin_until(lambda: reports() > n, timeout=10)
    finally:
        g.close()
    plant = [{kv.key: kv.value for kv in s.values} for d in diags for s in d.status
             if s.name == "hopper/plant"]
    assert int(plant[-1]["recorder_holds"]) >= 1 and plant[-1]["recorder_given_up"] == "0", [
        (d["sim_time"], d["recorder_holds"], d["recorder_given_up"]) for d in plant]
    with AnyReader([bag]) as reader:
        stamps = [reader.deserialize(raw, c.msgtype).header.stamp
                  for c, _t, raw in reader.messages() if c.topic == "/hopper/sensors"]
    ns = [s.sec * 10**9 + s.nanosec for s in stamps]
    assert ns[-1] * 1e-9 > t_thawed + 0.9
    assert all(b - a == 1_000_000 for a, b in zip(ns, ns[1:]))


def _chain_writers(g: Graph):
    from hopper_msgs.msg import LegSensors, TorqueCommand
    from hopper_runtime.node import stream_qos

    node = g.rcl()
    return {t: node.create_publisher(m, t, stream_qos()) for t, m in (
        ("/hopper/sensors", LegSensors), ("/hopper/state", HopperState),
        ("/hopper/torque_command", TorqueCommand))}


def _publish(pub, stamps_ms):
    for ms in stamps_ms:
        msg = pub.msg_type()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ms, 1000)
        msg.header.stamp.nanosec *= 1_000_000
        pub.publish(msg)


def _counts(bag) -> dict[str, int]:
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


@pytest.mark.parametrize("answered", [True, False])
def test_a_stopped_recorder_waits_for_the_chain_to_answer_the_newest_sample(tmp_path, answered):
    """SIGINT reaches the recorder while the states of the last 50 samples are still on their
    way: it records them as they come, while their writer lives (with ``answered``); a writer
    that never answers holds it only for ``drain_limit``, said in its log."""
    import time

    bag = tmp_path / "drain"
    g = Graph(tmp_path)
    try:
        rec = g.start("hopper_bag", "recorder", "-p", f"output:={bag}", "-p", "drain_limit:=3.0")
        pubs = _chain_writers(g)
        assert g.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 30)
        _publish(pubs["/hopper/sensors"], range(100))
        _publish(pubs["/hopper/torque_command"], range(100))
        _publish(pubs["/hopper/state"], range(50))
        g.spin_until(lambda: False, 1.0)  # delivered
        rec.popen.send_signal(signal.SIGINT)
        time.sleep(1.0)  # longer than a recorder takes to stop with nothing to wait for
        if answered:
            _publish(pubs["/hopper/state"], range(50, 100))
        rec.popen.wait(timeout=20)
        assert rec.popen.returncode == 0, rec.stderr()
        rec.returncode = 0
    finally:
        g.close()
    counts = _counts(bag)
    assert counts["/hopper/sensors"] == 100 and counts["/hopper/torque_command"] == 100
    assert counts["/hopper/state"] == (100 if answered else 50), counts
    said = "/hopper/state not answering the newest /hopper/sensors sample" in rec.stderr()
    assert said != answered, rec.stderr()


def test_a_stopping_node_waits_for_a_frozen_reader_to_acknowledge(tmp_path):
    """A node's exit waits (up to its limit) for every reader of its reliable writers to
    acknowledge; what a frozen recorder had not yet acknowledged reaches the bag once it runs
    again, and while it is frozen the wait names the topic."""
    import os

    from hopper_runtime.node import deliver

    bag = tmp_path / "acked"
    g = Graph(tmp_path)
    try:
        rec = g.start("hopper_bag", "recorder", "-p", f"output:={bag}")
        pubs = _chain_writers(g)
        assert g.spin_until(lambda: all(p.get_subscription_count() for p in pubs.values()), 30)
        assert deliver([g.rcl()], 5.0) == []  # nothing sent, nothing to wait for
        os.kill(rec.popen.pid, signal.SIGSTOP)
        try:
            _publish(pubs["/hopper/sensors"], range(20))
            assert deliver([g.rcl()], 0.5) == ["/hopper/sensors"]
        finally:
            os.kill(rec.popen.pid, signal.SIGCONT)
        assert deliver([g.rcl()], 10.0) == []
        for pub in pubs.values():  # gone at once, as when the node's process exits
            g.rcl().destroy_publisher(pub)
        g.stop(rec, timeout=20)
    finally:
        g.close()
    assert _counts(bag).get("/hopper/sensors") == 20


def test_the_estimators_first_answer_waits_for_every_reader_it_is_told_of(tmp_path):
    """With ``wait_for_subscribers:=2`` a sample that comes while one reader matches the state
    writer is not answered; once a second matches, the next is. A bad count is refused."""
    from hopper_bringup.config import default_config

    cfg = str(default_config())
    g = Graph(tmp_path)
    try:
        est = g.start("hopper_control", "estimator", "--params-file", cfg,
                      "-p", "wait_for_subscribers:=2")
        bad = g.start("hopper_control", "controller", "--params-file", cfg,
                      "-p", "wait_for_subscribers:=17", expect=2)
        first = g.collect(HopperState, "/hopper/state")
        sensors = _chain_writers(g)["/hopper/sensors"]
        assert g.spin_until(lambda: sensors.get_subscription_count() >= 1
                            and g.rcl().count_publishers("/hopper/state") >= 1, 30)
        _publish(sensors, [0])
        assert not g.spin_until(lambda: bool(first), 1.0)  # held: one reader of two
        second = g.collect(HopperState, "/hopper/state")
        for ms in range(1, 300):  # until the estimator's writer has matched the second too
            _publish(sensors, [ms])
            if g.spin_until(lambda: bool(second), 0.1):
                break
        g.spin_until(lambda: len(first) == len(second), 5.0)
        # the first answer went to both readers: neither heard anything before the other
        assert second and [m.header.stamp for m in first] == [m.header.stamp for m in second]
        assert bad.popen.wait(timeout=60) == 2
        assert "wait_for_subscribers: allowed range is [0, 16]" in bad.stderr()
    finally:
        g.close()
    assert est.returncode == 0


def test_a_recorder_that_falls_behind_counts_what_it_lost_and_where(tmp_path):
    """A writer with a shallow history (10) sends 2,000 samples while the recorder is frozen
    (SIGSTOP), then 100 more: it overwrote what the recorder had not acknowledged, so those
    are gone. The recorder counts them from the writer's sequence numbers, says so in its log,
    and keeps the account in the bag: recorded and lost add up to every sample sent from the
    first it got, and each
    missing stamp lies in a span of the account, which the analysis marks as gaps."""
    import os

    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from hopper_bag.losses import KEY
    from hopper_ident.analysis import gaps, load
    from hopper_msgs.msg import LegSensors
    from hopper_runtime.node import deliver

    bag = tmp_path / "behind"
    g = Graph(tmp_path)
    try:
        rec = g.start("hopper_bag", "recorder", "-p", f"output:={bag}", "-p",
                      "topics:=['/hopper/sensors']")
        pub = g.rcl().create_publisher(LegSensors, "/hopper/sensors", QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        assert g.spin_until(lambda: pub.get_subscription_count() >= 1, 30)
        _publish(pub, range(100))
        assert deliver([g.rcl()], 10.0) == []
        os.kill(rec.popen.pid, signal.SIGSTOP)
        try:
            _publish(pub, range(100, 2100))
        finally:
            os.kill(rec.popen.pid, signal.SIGCONT)
        _publish(pub, range(2100, 2200))
        assert deliver([g.rcl()], 10.0) == []
        g.stop(rec, timeout=20)
    finally:
        g.close()
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    account = json.loads(meta["custom_data"][KEY])["/hopper/sensors"]
    run = load(bag)
    got = [round(x * 1000) for x in run.t]
    # from the first it got (those sent before its reader matched the writer are not lost)
    assert got[0] < 100 and got[:100 - got[0]] == list(range(got[0], 100))
    missing = sorted(set(range(got[0], 2200)) - set(got))
    assert missing and account["lost"] == len(missing), (account["lost"], len(missing))
    assert got[-1] == 2199  # the writer's history after the freeze reached the bag
    assert sum(n for _, _, n in account["spans"]) == len(missing)
    assert all(any(a < ms * 1_000_000 < b for a, b, _ in account["spans"]) for ms in missing)
    marked = set(gaps(run))  # the periods [t_k, t_k+1] that lack samples
    assert marked == {k for k in range(len(got) - 1) if got[k + 1] - got[k] > 1}
    assert f"lost {len(missing)} messages of /hopper/sensors" in run.lacks()
    assert "fell behind" in rec.stderr() and "the bag lacks messages" in rec.stderr(), \
        rec.stderr()


def test_a_recorder_refuses_a_bad_parameter_by_name_and_writes_nothing(tmp_path):
    bag = tmp_path / "bag"
    g = Graph(tmp_path)
    try:
        cases = {"output: a new bag directory is required": [],
                 "topics: unknown ['/nope']; allowed: /hopper/sensors": [
                     "-p", f"output:={bag}", "-p", "topics:=['/nope']"],
                 "history_depth: allowed range is [10, 1000000]": [
                     "-p", f"output:={bag}", "-p", "history_depth:=5"],
                 "drain_limit: allowed range is [0, 120]": [
                     "-p", f"output:={bag}", "-p", "drain_limit:=121.0"],
                 "drain_limit: a float is required": [
                     "-p", f"output:={bag}", "-p", "drain_limit:=soon"]}
        procs = {why: g.start("hopper_bag", "recorder", *args, expect=2)
                 for why, args in cases.items()}
        for why, proc in procs.items():
            assert proc.popen.wait(timeout=60) == 2
            assert f"bad parameter: {why}" in proc.stderr(), proc.stderr()
    finally:
        g.close()
    assert not bag.exists()  # refused before the bag was begun
