"""Declare the model's parameters on a node with descriptors and build HopperParams (ROS edge)."""

from __future__ import annotations

from dataclasses import fields

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

from hopper_sim.params import HopperParams, ParameterError


def declare(node, name: str, default, description: str, lo: float | None = None,  # noqa: ANN001
            hi: float | None = None, read_only: bool = True):
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if lo is not None and hi is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return node.declare_parameter(name, default, desc).value


def declare_model(node) -> HopperParams:  # noqa: ANN001
    """Declare every HopperParams field (default: Table 1) and validate them together."""
    defaults = HopperParams()
    values = {f.name: float(declare(node, f.name, float(getattr(defaults, f.name)),
                                    f"model parameter {f.name} (SI), see hopper_sim.params"))
              for f in fields(HopperParams)}
    return HopperParams(**values)


def spin(factory, args: list[str] | None = None) -> None:  # noqa: ANN001
    """Jazzy's node main, with a graceful stop: SIGINT and SIGTERM only set a flag, the callback
    that runs finishes (a plant step is never cut in half, a KeyboardInterrupt never lands in
    compiled code), then the node is cleaned up and the process exits 0.

    ``factory()`` builds the node; ``on_exit()``, if the node has it, runs before the node is
    destroyed (the recorder finishes its bag there)."""
    import signal
    import time

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop: list[int] = []
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.append(1))
    node = None
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            getattr(node, "on_exit", lambda: None)()
            time.sleep(0.2)  # let the reliable writers deliver what they last sent
            node.destroy_node()
        rclpy.try_shutdown()


def fail(node, exc: Exception) -> None:  # noqa: ANN001
    node.get_logger().fatal(f"bad parameter: {exc}")
    raise SystemExit(2) from exc


__all__ = ["declare", "declare_model", "fail", "spin", "ParameterError"]
