"""A node's parameter declared with a range: ``ros2 param describe`` shows the range, and a
start-up value outside it, or of another type, is refused with the parameter's name and what it
allows. An integer parameter gets an integer range: rclpy checks a floating-point range on
doubles only, so an integer held to one would take any value."""

import itertools

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from hopper_runtime.node import declare

DOMAIN = 232  # apart from the graph tests' domains (graph_harness.unique_domain) and test_loop's
_names = itertools.count()


@pytest.fixture
def node_with():
    """Nodes made with these start-up values (as ``-p name:=value`` gives them)."""
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    made = []

    def make(**values):
        node = Node(f"params_probe_{next(_names)}", context=context,
                    parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])
        made.append(node)
        return node

    try:
        yield make
    finally:
        for node in made:
            node.destroy_node()
        rclpy.shutdown(context=context)


def _depth(node):
    return declare(node, "depth", 10_000, "messages held", 10, 1_000_000)


def test_an_integer_parameter_is_held_to_an_integer_range(node_with):
    node = node_with()
    assert _depth(node) == 10_000
    desc = node.describe_parameter("depth")
    assert not desc.floating_point_range
    assert (desc.integer_range[0].from_value, desc.integer_range[0].to_value) == (10, 1_000_000)
    for bad in (5, 1_000_001, -1):
        with pytest.raises(ValueError, match=r"^depth: allowed range is \[10, 1000000\] "):
            _depth(node_with(depth=bad))
    assert _depth(node_with(depth=10)) == 10  # the ends are in it
    assert _depth(node_with(depth=1_000_000)) == 1_000_000
    with pytest.raises(ValueError, match="^depth: an integer is required "):
        _depth(node_with(depth=2.5))


def test_a_float_parameter_is_held_to_a_floating_point_range(node_with):
    node = node_with()
    assert declare(node, "limit", 10.0, "seconds", 0.0, 120.0) == 10.0
    desc = node.describe_parameter("limit")
    assert not desc.integer_range
    assert (desc.floating_point_range[0].from_value,
            desc.floating_point_range[0].to_value) == (0.0, 120.0)
    with pytest.raises(ValueError, match=r"^limit: allowed range is \[0, 120\] "):
        declare(node_with(limit=120.5), "limit", 10.0, "seconds", 0.0, 120.0)
    with pytest.raises(ValueError, match="^limit: a float is required "):
        declare(node_with(limit="soon"), "limit", 10.0, "seconds", 0.0, 120.0)
