"""``ros2 run hopper_control estimator``: /hopper/sensors -> /hopper/state, /hopper/events."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from hopper_msgs.msg import HopperState, LegSensors, PhaseEvent
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from hopper_control.estimator import EstimatorConfig, PhaseEstimator
from hopper_sim.graph_loop import HotPublisher
from hopper_sim.node_params import (ParameterError, declare, declare_lease, declare_model, fail,
                                    spin, stream_qos)
from hopper_sim.ros_convert import SENSORS, STATE

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class Estimator(Node):
    def __init__(self, **options) -> None:  # noqa: ANN003 - rclpy Node options
        super().__init__("estimator", **options)
        try:
            params = declare_model(self)
            cfg = EstimatorConfig(
                min_dwell=declare(self, "min_dwell", 0.02, "shortest phase [s]", 0.0, 1.0),
                z_noise=declare(self, "z_noise", 10e-6, "z measurement sigma [m]", 1e-9, 0.1))
            lease = declare_lease(self)
        except ParameterError as exc:
            fail(self, exc)
        self.core = PhaseEstimator(params, cfg)
        # both offer liveliness: a lockstep plant watches this process through /hopper/events
        self.pub_state = HotPublisher(self.create_publisher(HopperState, "/hopper/state",
                                                            stream_qos(lease)))
        self.pub_event = self.create_publisher(PhaseEvent, "/hopper/events", stream_qos(lease))
        # the sensor stream is the hot path: served outside the executor (node_params.spin),
        # and taken and sent as CDR bytes (hopper_sim.wire)
        self.hot_subscriptions = [self.create_subscription(
            LegSensors, "/hopper/sensors", self.on_sensors, QOS, raw=True)]

    def on_sensors(self, data: bytes) -> None:
        """Sensor sample (LegSensors CDR) -> filtered state and phase events, stamped with the
        sample's stamp and frame."""
        sec, nanosec, frame, z, p, _omega, _leg, torque, _commanded = SENSORS.decode(data)
        t = sec + nanosec * 1e-9
        if t == self.core.t_prev:  # sent again for a reader that joined late: answered
            return
        if self.core.t_prev is not None and t < self.core.t_prev:
            self.get_logger().warning("sensor time went backwards: estimator reset")
            self.core.reset()
        est, events = self.core.update(t, z, p, torque)
        for kind, e in events:
            ev = PhaseEvent(event=int(kind), hop=e.hop, body_height=e.z, body_velocity=e.zdot,
                            actuator_velocity=e.pdot)
            ev.header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame.decode())
            self.pub_event.publish(ev)
        self.pub_state.publish(STATE.encode(sec, nanosec, frame, int(est.phase), est.z, est.zdot,
                                            est.p, est.pdot, est.hop))


def main(args: list[str] | None = None) -> None:
    spin(Estimator, args)
