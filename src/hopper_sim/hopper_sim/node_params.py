"""Declare the model's parameters on a node with descriptors and build HopperParams (ROS edge)."""

from __future__ import annotations

from dataclasses import fields

from hopper_runtime.node import declare
from hopper_sim.params import HopperParams


def declare_model(node) -> HopperParams:
    """Declare every HopperParams field (default: Table 1) and validate them together."""
    defaults = HopperParams()
    values = {f.name: float(declare(node, f.name, float(getattr(defaults, f.name)),
                                    f"model parameter {f.name} (SI), see hopper_sim.params"))
              for f in fields(HopperParams)}
    return HopperParams(**values)
