"""ROS 2 launch file for a full ROS install: the same graph as ``./hopper run``.

    ros2 launch hopper_bringup hopper.launch.py controller:=paper params:=my.yaml seed:=1
    ros2 launch hopper_bringup hopper.launch.py compose:=true     # one process

It is a thin mirror of the launcher: the node list and their arguments come from
``hopper_bringup.launcher.node_specs`` so the two cannot drift apart.
"""

from hopper_bringup.launcher import node_specs


def generate_launch_description():  # noqa: ANN201 - launch API
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    from hopper_bringup.cli import default_config

    def nodes(context):  # noqa: ANN001, ANN202
        import tempfile
        from pathlib import Path

        from hopper_bringup.launcher import node_commands

        def arg(name: str) -> str:
            return LaunchConfiguration(name).perform(context)

        params = arg("params") or str(default_config())
        options = dict(controller=arg("controller"), seed=int(arg("seed")),
                       duration=float(arg("duration")), plant=arg("plant"),
                       port=arg("port") or None, arm=arg("arm") == "true", cpus=arg("cpus"))
        compose = arg("compose") == "true"
        # the launch arguments go into a file of node-named sections after the configuration,
        # exactly as ./hopper run passes them (a parameters dict would land under /**, which
        # the configuration's node sections beat)
        workdir = Path(tempfile.mkdtemp(prefix="hopper-launch-"))
        (name, cmd), *_ = node_commands(Path(params), workdir=workdir, compose=compose,
                                        **options)
        files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
        if compose:
            return [Node(package="hopper_bringup", executable="graph", parameters=files,
                         arguments=cmd[1:cmd.index("--ros-args")], output="screen")]
        specs = node_specs(params, **options)
        return [Node(package=s["package"], executable=s["executable"], name=s["name"],
                     parameters=files, output="screen") for s in specs]

    return LaunchDescription([
        DeclareLaunchArgument("controller", default_value="paper",
                              description="paper | raibert | height"),
        DeclareLaunchArgument("params", default_value="",
                              description="one YAML for all nodes (default: embedded)"),
        DeclareLaunchArgument("seed", default_value="1", description="sensor noise seed"),
        DeclareLaunchArgument("plant", default_value="sim", description="sim | hardware"),
        DeclareLaunchArgument("port", default_value="",
                              description="hardware: serial port of the motor controller"),
        DeclareLaunchArgument("arm", default_value="false",
                              description="hardware: arm on the controller's first command"),
        DeclareLaunchArgument("duration", default_value="0",
                              description="the plant holds still after this many simulated "
                              "seconds (0: runs on)"),
        DeclareLaunchArgument("cpus", default_value="auto",
                              description="auto | none | a CPU list for the control chain "
                              "(see ./hopper run --cpus)"),
        DeclareLaunchArgument("compose", default_value="false",
                              description="true: the simulator's nodes in one process "
                              "(ros2 run hopper_bringup graph)"),
        OpaqueFunction(function=nodes),
    ])
