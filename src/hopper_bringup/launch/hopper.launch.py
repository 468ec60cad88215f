"""ROS 2 launch file for a full ROS install: the same graph as ``./hopper run``.

    ros2 launch hopper_bringup hopper.launch.py controller:=paper params:=my.yaml seed:=1
    ros2 launch hopper_bringup hopper.launch.py compose:=true     # one process

It is a thin mirror of the launcher: the node list and their arguments come from
``hopper_bringup.launcher.node_specs`` so the two cannot drift apart.
"""

from hopper_bringup.launcher import commands_for, node_specs
from hopper_runtime.node import EXIT_GRACE


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from hopper_bringup.config import default_config

    def nodes(context):
        import tempfile
        from pathlib import Path

        def arg(name: str) -> str:
            return LaunchConfiguration(name).perform(context)

        def number(name: str, kind: type):
            try:
                return kind(arg(name))
            except ValueError:
                raise ValueError(f"launch argument {name}:={arg(name)!r}: "
                                 f"{'an integer' if kind is int else 'a number'}") from None

        def flag(name: str) -> bool:
            if arg(name) not in ("true", "false"):
                raise ValueError(f"launch argument {name}:={arg(name)!r}: true or false")
            return arg(name) == "true"

        params = arg("params") or str(default_config())
        if not Path(params).is_file():
            raise ValueError(f"launch argument params:={params!r}: no such file")
        options = dict(controller=arg("controller"), seed=number("seed", int),
                       duration=number("duration", float), plant=arg("plant"),
                       port=arg("port") or None, arm=flag("arm"), cpus=arg("cpus"),
                       view=number("view", int) if arg("view") else None,
                       pace=number("pace", float),
                       hardware={k: (number(k, int) if k == "node_id" else arg(k))
                                 for k in ("can_interface", "can_channel", "node_id",
                                           "endpoints") if arg(k)})
        compose = flag("compose")
        # the launch arguments go into a file of node-named sections after the configuration,
        # exactly as ./hopper run passes them (a parameters dict would land under /**, which
        # the configuration's node sections beat)
        workdir = Path(tempfile.mkdtemp(prefix="hopper-launch-"))
        specs = node_specs(params, **options)
        (_name, cmd), *_ = commands_for(specs, params, workdir, compose)
        files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
        # Ctrl-C: a node's own stopping work and its exit limits (up to 2 s and 8.7 s) before
        # launch's SIGTERM, as ./hopper run waits for it (the default, 5 s, would cut them)
        stopping = dict(output="screen", sigterm_timeout=str(EXIT_GRACE))
        nodes = [Node(package=s["package"], executable=s["executable"], name=s["name"],
                      parameters=files, **stopping)
                 for s in specs if not compose or s["name"] == "view"]
        if compose:
            nodes.insert(0, Node(package="hopper_bringup", executable="graph", parameters=files,
                                 arguments=cmd[1:cmd.index("--ros-args")], **stopping))
        return nodes

    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, default, text in ARGUMENTS),
        OpaqueFunction(function=nodes),
    ])


ARGUMENTS = [  # name, default, description
    ("controller", "paper", "paper | raibert | height"),
    ("params", "", "one YAML for all nodes (default: embedded)"),
    ("seed", "1", "sensor noise seed"),
    ("plant", "sim", "sim | hardware"),
    ("port", "", "hardware: serial port of the motor controller"),
    ("can_interface", "", "hardware: CANSimple on this python-can interface (socketcan, "
     "udp_multicast) instead of ASCII on port"),
    ("can_channel", "", "hardware: CAN channel (can0; udp_multicast: a multicast group)"),
    ("node_id", "", "hardware: CAN node id of the motor axis (default 0)"),
    ("endpoints", "", "hardware, CAN: the board's flat_endpoints.json"),
    ("arm", "false", "hardware: arm on the controller's first command"),
    ("duration", "0", "the plant holds still after this many simulated seconds (0: runs on)"),
    ("pace", "0", "lockstep: at most this many simulated seconds per wall second (1: real "
     "time; 0: as fast as the chain answers)"),
    ("cpus", "auto", "auto | none | a CPU list for the control chain (see ./hopper run --cpus)"),
    ("compose", "false", "true: the simulator's nodes in one process "
     "(ros2 run hopper_bringup graph)"),
    ("view", "", "a port: the Foxglove live view (ros2 run hopper_bag view) on it; empty: none"),
]
