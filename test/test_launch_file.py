"""The ROS 2 launch file mirrors ./hopper run (no ros2 launch here: load it and compare)."""

import importlib.util
import sys
import types
from pathlib import Path

from ament_index_python.packages import get_package_share_directory

from hopper_bringup.launcher import node_commands, node_specs, placement


def _load_launch_file():
    path = Path(get_package_share_directory("hopper_bringup")) / "launch" / "hopper.launch.py"
    spec = importlib.util.spec_from_file_location("hopper_launch", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_launch_modules(recorded):
    """Minimal stand-ins of launch / launch_ros that record what the file builds."""
    launch = types.ModuleType("launch")
    actions = types.ModuleType("launch.actions")
    subs = types.ModuleType("launch.substitutions")
    ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")
    args = {}

    class DeclareLaunchArgument:
        def __init__(self, name, default_value="", description=""):
            args[name] = default_value

    class OpaqueFunction:
        def __init__(self, function):
            self.function = function

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, _context):
            return args[self.name]

    def Node(**kw):  # noqa: N802
        recorded.append(kw)
        return kw

    launch.LaunchDescription = lambda items: items
    actions.DeclareLaunchArgument, actions.OpaqueFunction = DeclareLaunchArgument, OpaqueFunction
    subs.LaunchConfiguration = LaunchConfiguration
    ros_actions.Node = Node
    return {"launch": launch, "launch.actions": actions, "launch.substitutions": subs,
            "launch_ros": ros, "launch_ros.actions": ros_actions}, args


def test_launch_file_lists_the_launchers_nodes_and_parameters(monkeypatch, tmp_path):
    recorded = []
    fakes, args = _fake_launch_modules(recorded)
    for name, mod in fakes.items():
        monkeypatch.setitem(sys.modules, name, mod)
    items = _load_launch_file().generate_launch_description()
    assert set(args) == {"controller", "params", "seed", "duration", "plant", "port", "arm",
                         "cpus", "compose"}
    assert args["controller"] == "paper" and args["duration"] == "0" and args["cpus"] == "auto"
    opaque = [i for i in items if hasattr(i, "function")][0]
    opaque.function(None)
    from hopper_bringup.cli import default_config

    expected = node_specs(str(default_config()), "paper", 1)
    assert [(n["package"], n["executable"]) for n in recorded] == [
        (s["package"], s["executable"]) for s in expected]
    # every node gets the configuration, then the launch arguments as node-named sections
    files = recorded[0]["parameters"]
    assert all(n["parameters"] == files for n in recorded) and files[0] == str(default_config())
    import yaml

    sections = yaml.safe_load(Path(files[1]).read_text())
    assert {k: v["ros__parameters"] for k, v in sections.items()} == {
        s["name"]: s["parameters"][1] for s in expected if s["parameters"][1]}
    # compose:=true: one process with the same files
    recorded.clear()
    args["compose"] = "true"
    opaque.function(None)
    assert len(recorded) == 1 and recorded[0]["executable"] == "graph"
    assert recorded[0]["arguments"] == ["--nodes", "plant,estimator,controller"]
    assert "name" not in recorded[0]  # a name would rename every composed node
    # and ./hopper run starts exactly these executables with these parameters
    import yaml

    cmds = node_commands(default_config(), "raibert", 5, tmp_path, duration=3.0)
    assert [c[0] for c in cmds] == ["plant", "estimator", "controller"]
    overrides = yaml.safe_load((tmp_path / "overrides.yaml").read_text())
    chain = {"cpus": placement("auto")[0]} if placement("auto")[0] else {}
    assert overrides == {"plant": {"ros__parameters": {"seed": 5, "run_until": 3.0, **chain}},
                         "controller": {"ros__parameters": {"law": "raibert", **chain}},
                         **({"estimator": {"ros__parameters": chain}} if chain else {})}
    assert all(c[1][-4:] == ["--params-file", str(default_config()), "--params-file",
                             str(tmp_path / "overrides.yaml")] for c in cmds)


def test_launch_file_hardware_arguments_swap_the_plant_for_the_driver(monkeypatch):
    recorded = []
    fakes, args = _fake_launch_modules(recorded)
    for name, mod in fakes.items():
        monkeypatch.setitem(sys.modules, name, mod)
    items = _load_launch_file().generate_launch_description()
    args.update(plant="hardware", port="/dev/ttyACM0", arm="true")
    [i for i in items if hasattr(i, "function")][0].function(None)
    assert [(n["package"], n["executable"]) for n in recorded] == [
        ("hopper_hw", "driver"), ("hopper_control", "estimator"),
        ("hopper_control", "controller")]
    # realtime hardware: --cpus auto leaves the driver where the kernel puts it, at SCHED_FIFO
    import yaml

    from hopper_bringup.launcher import RT_PRIORITY

    driver = yaml.safe_load(Path(recorded[0]["parameters"][1]).read_text())["driver"]
    assert driver["ros__parameters"] == {"port": "/dev/ttyACM0", "arm_on_start": True,
                                         "rt_priority": RT_PRIORITY}


def test_a_bad_controller_or_plant_is_refused_with_the_allowed_values():
    import pytest

    from hopper_bringup.cli import default_config

    with pytest.raises(ValueError, match="controller = 'bogus': allowed: paper, raibert, height"):
        node_specs(default_config(), "bogus", 1)
    with pytest.raises(ValueError, match="plant = 'real': allowed: sim, hardware"):
        node_specs(default_config(), "paper", 1, plant="real")


def test_overrides_file_has_no_yaml_aliases(tmp_path):
    """rcl's parameter parser reads no anchors: one dict shared by two nodes is written out
    twice, not as &id001 / *id001 (the plant then never started)."""
    import yaml

    from hopper_bringup.launcher import write_overrides

    shared = {"cpus": "1"}
    path = write_overrides(tmp_path, {"estimator": shared, "controller": shared})
    text = path.read_text()
    assert "&" not in text and "*" not in text
    assert yaml.safe_load(text) == {"estimator": {"ros__parameters": shared},
                                    "controller": {"ros__parameters": shared}}
