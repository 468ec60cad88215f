"""``ros2 run hopper_bringup graph``: the graph's nodes composed in one process, on one loop.

    ros2 run hopper_bringup graph [--nodes plant,estimator,controller[,recorder]] \\
        --ros-args --params-file CONFIG.yaml

The nodes are the same classes, with the same names, topics, parameters and services, as the
separate executables (``ros2 run hopper_sim plant`` ...); a node-named section of a parameter
file reaches its node as it would in its own process. The hot path's bytes pass between them in
the process (``hopper_runtime.loop``), which makes a lockstep run several times faster, with
the same streams. Separate processes isolate the nodes from each other: a node that dies takes
only itself down, which is what the hardware driver and the robustness tests want.
"""

from __future__ import annotations

import argparse
import importlib
import sys

COMPOSABLE = {"plant": "hopper_sim.plant_node:Plant",
              "estimator": "hopper_control.estimator_node:Estimator",
              "controller": "hopper_control.controller_node:Controller",
              "recorder": "hopper_bag.recorder_node:Recorder"}
DEFAULT_NODES = "plant,estimator,controller"


def node_classes(names: str) -> list:
    """'plant,estimator' -> the node classes, in the order given (a bad name is an error)."""
    out = []
    for name in names.split(","):
        if name not in COMPOSABLE:
            raise ValueError(f"--nodes: unknown node {name!r}; allowed: {', '.join(COMPOSABLE)}")
        module, cls = COMPOSABLE[name].split(":")
        out.append(getattr(importlib.import_module(module), cls))
    return out


def main(args: list[str] | None = None) -> None:
    from rclpy.utilities import remove_ros_args

    from hopper_runtime.node import spin_nodes

    argv = sys.argv if args is None else args
    parser = argparse.ArgumentParser(prog="graph", description=__doc__.split("\n\n")[0])
    parser.add_argument("--nodes", default=DEFAULT_NODES,
                        help=f"comma-separated, of {', '.join(COMPOSABLE)} "
                        f"(default {DEFAULT_NODES})")
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    try:
        classes = node_classes(opts.nodes)
    except ValueError as exc:
        parser.error(str(exc))
    # the recorder last: it finishes its bag after the others stopped publishing
    classes.sort(key=lambda c: c.__name__ == "Recorder")
    spin_nodes(classes, argv)


if __name__ == "__main__":
    main()
