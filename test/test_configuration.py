"""The embedded configuration cannot drift: every key it sets is a parameter its node declares
(rcl ignores a key no node declares, silently)."""

import yaml

SECTIONS = {"plant": "hopper_sim.plant_node:Plant",
            "estimator": "hopper_control.estimator_node:Estimator",
            "controller": "hopper_control.controller_node:Controller"}


def _build(cls_path: str, ctx):
    import importlib

    module, cls = cls_path.split(":")
    return getattr(importlib.import_module(module), cls)(context=ctx)


def test_every_key_of_the_default_configuration_is_declared_by_its_node():
    import rclpy
    from rclpy.context import Context

    from hopper_bringup.config import default_config

    cfg = default_config()
    doc = yaml.safe_load(cfg.read_text())
    assert set(doc) == {"/**", *SECTIONS}, set(doc)  # no section for a node that is not there
    ctx = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(cfg)], context=ctx)
    try:
        for name, cls_path in SECTIONS.items():
            node = _build(cls_path, ctx)
            try:
                keys = {**doc["/**"]["ros__parameters"], **doc[name]["ros__parameters"]}
                missing = sorted(k for k in keys if not node.has_parameter(k))
                assert not missing, f"{name}: {missing} set in {cfg.name}, not declared"
                # and the file's values reached the node (a typo'd section would not)
                for key, value in doc[name]["ros__parameters"].items():
                    assert node.get_parameter(key).value == value, (name, key)
            finally:
                node.destroy_node()
    finally:
        ctx.try_shutdown()


def test_the_laws_have_one_default_the_embedded_configuration():
    """What a node or ``./hopper simulate`` gets without a configuration file is what the
    embedded file sets: the law's defaults are not a second, drifting copy."""
    from hopper_bringup.config import default_config
    from hopper_sim.law_config import LawConfig

    ctrl = yaml.safe_load(default_config().read_text())["controller"]["ros__parameters"]
    laws = {k: v for k, v in ctrl.items() if hasattr(LawConfig, k)}
    assert set(laws) >= {"law", "taubar", "kp", "kd"}
    assert LawConfig() == LawConfig.from_section(ctrl)
    for key, value in laws.items():
        assert getattr(LawConfig(), key) == value, key
