"""ROS 2 launch file for a full ROS install: the same graph as ``./hopper run``.

    ros2 launch hopper_bringup hopper.launch.py controller:=paper params:=my.yaml seed:=1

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
        params = LaunchConfiguration("params").perform(context) or str(default_config())
        specs = node_specs(params, LaunchConfiguration("controller").perform(context),
                           int(LaunchConfiguration("seed").perform(context)),
                           duration=float(LaunchConfiguration("duration").perform(context)),
                           plant=LaunchConfiguration("plant").perform(context),
                           port=LaunchConfiguration("port").perform(context) or None,
                           arm=LaunchConfiguration("arm").perform(context) == "true",
                           cpus=LaunchConfiguration("cpus").perform(context))
        return [Node(package=s["package"], executable=s["executable"], name=s["name"],
                     parameters=s["parameters"], output="screen") for s in specs]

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
        OpaqueFunction(function=nodes),
    ])
