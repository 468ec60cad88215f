"""What the recorder records and how it is told: the contract's topics with their types, the
latched ones, the control chain's streams, and the recorder's parameters declared on its node
(:mod:`hopper_bag.recorder_node`; the Foxglove bridge offers the same topics)."""

from __future__ import annotations

from hopper_runtime.node import declare

DEFAULT_TOPICS = [
    ("/hopper/sensors", "hopper_msgs/msg/LegSensors"),
    ("/hopper/torque_command", "hopper_msgs/msg/TorqueCommand"),
    ("/hopper/state", "hopper_msgs/msg/HopperState"),
    ("/hopper/events", "hopper_msgs/msg/PhaseEvent"),
    ("/hopper/hop_summary", "hopper_msgs/msg/HopSummary"),
    ("/hopper/sim/truth", "hopper_msgs/msg/HopperState"),
    ("/hopper/plant_info", "hopper_msgs/msg/PlantInfo"),
    ("/hopper/markers", "visualization_msgs/msg/MarkerArray"),
    ("/hopper/applied_torque", "hopper_msgs/msg/AppliedTorque"),
    ("/joint_states", "sensor_msgs/msg/JointState"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
    ("/clock", "rosgraph_msgs/msg/Clock"),
]
LATCHED = {"/hopper/plant_info", "/hopper/hop_summary"}
CHAIN = ("/hopper/sensors", "/hopper/state", "/hopper/torque_command")


def declare_recording(node) -> tuple[str, list[str], float, int]:
    """Declare the recorder's parameters on ``node``: (output, topics, drain_limit,
    history_depth). Raises ValueError naming a bad one and what it allows."""
    out = node.declare_parameter("output", "").value
    topics = node.declare_parameter("topics", [t for t, _ in DEFAULT_TOPICS]).value
    drain_limit = declare(node, "drain_limit", 10.0, "stopping: wait up to this long [s] for "
                          "the chain's streams to answer the newest sample (0-120)", 0.0, 120.0)
    if not out:
        raise ValueError("output: a new bag directory is required")
    known = dict(DEFAULT_TOPICS)
    unknown = [t for t in topics if t not in known]
    if unknown:
        raise ValueError(f"topics: unknown {unknown}; allowed: {', '.join(known)}")
    # messages of a topic received and not yet taken: beyond, the oldest are lost (counted
    # from the writers' sequence numbers, said in the log and kept in the bag)
    depth = declare(node, "history_depth", 10_000, "messages of a topic held for a recorder "
                    "that falls behind (10,000: 10 s of a 1 kHz stream)", 10, 1_000_000)
    return out, list(topics), drain_limit, depth
