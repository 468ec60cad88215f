"""The composed graph (``ros2 run hopper_bringup graph``): the same nodes in one process."""

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hopper_msgs.msg import HopperState, LegSensors, TorqueCommand

QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


def _stamp(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def test_composed_nodes_are_the_graphs_nodes_and_outside_listeners_see_every_sample(graph):
    from hopper_bringup.config import default_config

    g = graph
    # listeners outside the process: the hot path's bytes then go to DDS too, and each
    # composed subscriber must drop the DDS copy of what it already had in the process
    sensors = g.collect(LegSensors, "/hopper/sensors", QOS)
    states = g.collect(HopperState, "/hopper/state", QOS)
    commands = g.collect(TorqueCommand, "/hopper/torque_command", QOS)
    diags = g.collect(DiagnosticArray, "/diagnostics")
    proc = g.start("hopper_bringup", "graph", "--params-file", str(default_config()),
                   "-p", "run_until:=3.0", "-p", "wait_for_subscribers:=2")  # this process too
    node = g.rcl()
    assert g.spin_until(lambda: {"plant", "estimator", "controller"}
                        <= set(node.get_node_names()), timeout=30)

    def plant() -> dict:
        return {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}

    assert g.spin_until(lambda: plant().get("finished") == "true", timeout=120), proc.stderr()
    # every step answered once: a composed subscriber that also took the DDS copy of a sample
    # it had in the process would answer it twice, and the plant would count a stale command
    assert plant()["steps"] == "3000" and plant()["stale_stamp"] == "0", plant()
    # every stream's last sample comes, however far behind this process is (beside two busy
    # loops one stream ended at 2.19 s of 3 when the wait for the commands' last was over)
    g.spin_until(lambda: all(s and _stamp(s[-1]) == 2_999_000_000
                             for s in (sensors, states, commands)), timeout=60)
    sent_again = int(plant()["samples_sent_again"])
    for topic, stream in (("sensors", sensors), ("state", states), ("torque_command", commands)):
        # this process cannot keep up with the composed graph and loses samples (a reliable
        # writer's history is 1 s); what it gets comes in order, up to the end, each once but
        # for the plant's repeats of a sample whose reader matched after it went out (this
        # process's, late on a loaded machine: the first sample twice), answered alike
        stamps = [_stamp(m) for m in stream]
        assert len(stamps) > 500 and stamps[-1] == 2_999_000_000, (len(stamps), stamps[-1:])
        back = [k for k in range(1, len(stamps)) if stamps[k] < stamps[k - 1]]
        assert not back, (f"/hopper/{topic}: {len(back)} sample(s) before the one before; "
                          f"the first ones with neighbours: "
                          f"{[stamps[max(k - 2, 0):k + 2] for k in back[:3]]}")
        repeats = [k for k in range(1, len(stamps)) if stamps[k] == stamps[k - 1]]
        assert all(stream[k] == stream[k - 1] for k in repeats), f"/hopper/{topic}"
        assert len(repeats) <= sent_again, (topic, len(repeats), sent_again)
    assert max(c.torque for c in commands) > 1.0  # it hops: the stance push
    # the graph sees the nodes' own endpoints, as with separate processes
    subs = {i.node_name for i in node.get_subscriptions_info_by_topic("/hopper/sensors")}
    assert "estimator" in subs
    assert g.stop(proc) == 0, proc.stderr()


def test_an_unknown_composed_node_is_refused(graph):
    import subprocess

    from graph_harness import executable

    out = subprocess.run([str(executable("hopper_bringup", "graph")), "--nodes",
                          "plant,driver"], env=graph.env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    assert "unknown node 'driver'; allowed: plant, estimator, controller, recorder" in out.stderr
