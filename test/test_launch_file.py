"""./hopper run and the launch file build the graph from one function (node_specs); the launch
file itself is driven by the real `ros2 launch` in test_ros2_tools.py."""

from pathlib import Path

import pytest

from hopper_bringup.launcher import node_commands, node_specs, placement


def test_run_starts_exactly_the_specs_executables_with_their_overrides(tmp_path):
    import yaml

    from hopper_bringup.config import default_config

    cmds = node_commands(default_config(), "raibert", 5, tmp_path, duration=3.0)
    assert [c[0] for c in cmds] == ["plant", "estimator", "controller"]
    overrides = yaml.safe_load((tmp_path / "overrides.yaml").read_text())
    chain = {"cpus": placement("auto")[0]} if placement("auto")[0] else {}
    assert overrides == {"plant": {"ros__parameters": {"seed": 5, "run_until": 3.0, **chain}},
                         "controller": {"ros__parameters": {"law": "raibert", **chain}},
                         **({"estimator": {"ros__parameters": chain}} if chain else {})}
    assert all(c[1][-4:] == ["--params-file", str(default_config()), "--params-file",
                             str(tmp_path / "overrides.yaml")] for c in cmds)
    # composed: one process holds the chain; the live view keeps a process of its own
    cmds = node_commands(default_config(), "paper", 1, tmp_path, compose=True, view=0)
    assert [c[0] for c in cmds] == ["graph", "view"]
    assert cmds[0][1][1:3] == ["--nodes", "plant,estimator,controller"]


def test_recording_in_lockstep_holds_every_first_answer_for_the_recorder(tmp_path):
    """With a recorder the plant waits for two readers and the recorder's word, and the
    estimator's and controller's first answers wait for two readers each; on hardware (real
    time) only the plant-side rules of the driver apply."""
    from hopper_bringup.config import default_config

    def overrides(**kw) -> dict:
        return {s["name"]: s["parameters"][1] for s in
                node_specs(default_config(), "paper", 1, record=tmp_path / "bag", **kw)
                if s["name"] != "recorder"}

    sim = overrides()
    assert sim["plant"]["wait_for_subscribers"] == 2 and sim["plant"]["wait_for_recorder"]
    assert sim["estimator"]["wait_for_subscribers"] == 2
    assert sim["controller"]["wait_for_subscribers"] == 2
    hw = overrides(plant="hardware", port="/dev/null")
    assert "wait_for_subscribers" not in hw["estimator"]
    assert "wait_for_subscribers" not in hw["controller"]
    assert "wait_for_subscribers" not in {k for s in node_specs(default_config(), "paper", 1)
                                          for k in s["parameters"][1]}


def test_a_bad_controller_or_plant_is_refused_with_the_allowed_values():
    import pytest

    from hopper_bringup.config import default_config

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


@pytest.mark.ros2_tools
def test_the_launch_file_gives_every_node_its_whole_exit_before_sigterm():
    """launch's default 5 s from SIGINT to SIGTERM is shorter than a node's stopping work and
    exit limits; every node of the launch description (separate and composed) waits as long
    as ./hopper run does."""
    from graph_harness import ros2_tools

    ros2_tools()  # where ./hopper test is installing them, after the install
    pytest.importorskip("launch_ros")
    import importlib.util

    from ament_index_python.packages import get_package_share_directory
    from launch import LaunchContext
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.utilities import perform_substitutions

    from hopper_runtime.node import EXIT_GRACE

    path = Path(get_package_share_directory("hopper_bringup")) / "launch" / "hopper.launch.py"
    spec = importlib.util.spec_from_file_location("hopper_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for compose in ("false", "true"):
        ld = module.generate_launch_description()
        ctx = LaunchContext()
        for entity in ld.entities:
            if isinstance(entity, DeclareLaunchArgument):
                entity.visit(ctx)
        ctx.launch_configurations["compose"] = compose
        opaque = [e for e in ld.entities if isinstance(e, OpaqueFunction)][0]
        nodes = opaque.execute(ctx)
        assert len(nodes) == (1 if compose == "true" else 3)
        for node in nodes:
            assert float(perform_substitutions(ctx, node.sigterm_timeout)) == EXIT_GRACE


def test_a_duration_or_pace_out_of_its_range_is_refused_with_the_plants_range():
    from dataclasses import fields

    from hopper_bringup.config import default_config
    from hopper_bringup.launcher import PACE
    from hopper_sim.plant_core import PlantConfig

    # the launcher refuses a pace before the plant would, on the plant's own range
    plant_range = next(f.metadata["range"] for f in fields(PlantConfig)
                       if f.name == "lockstep_pace")
    assert PACE == plant_range
    for bad in ({"pace": -0.5}, {"pace": PACE[1] + 1}, {"duration": -5.0},
                {"duration": float("nan")}):
        with pytest.raises(ValueError, match=f"^{next(iter(bad))} = .*: allowed range is "):
            node_specs(default_config(), "paper", 1, **bad)
    assert node_specs(default_config(), "paper", 1, duration=0.0, pace=PACE[1])  # the ends
