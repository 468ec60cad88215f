"""``ros2 run hopper_control estimator``: /hopper/sensors -> /hopper/state, /hopper/events."""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from hopper_control.estimator import EstimatorConfig, PhaseEstimator
from hopper_control.figure import Decimator, LegFigure, Part
from hopper_msgs.msg import HopperState, LegSensors, PhaseEvent
from hopper_runtime.codecs import SENSORS, STATE
from hopper_runtime.loop import HotPublisher
from hopper_runtime.node import (
    FirstAnswerHold,
    declare,
    declare_lease,
    fail,
    spin,
    stream_qos,
)
from hopper_sim.node_params import declare_model
from hopper_sim.params import ParameterError

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class Estimator(Node):
    def __init__(self, **options) -> None:
        super().__init__("estimator", **options)
        try:
            params = declare_model(self)
            cfg = EstimatorConfig(
                min_dwell=declare(self, "min_dwell", 0.02, "shortest phase [s]", 0.0, 1.0),
                z_noise=declare(self, "z_noise", 10e-6, "z measurement sigma [m]", 1e-9, 0.1))
            lease = declare_lease(self)
            self.hold = FirstAnswerHold(self)
            rate = declare(self, "marker_rate", 30.0, "markers of the leg on /hopper/markers "
                           "per second of sample time, while somebody listens (0: off)",
                           0.0, 120.0)
            self.figure = LegFigure(params.l0)
            self.markers_due = Decimator(rate)
        except (ParameterError, ValueError) as exc:
            fail(self, exc)
        self.core = PhaseEstimator(params, cfg)
        self.frame = declare(self, "marker_frame", "world", "fixed frame of the markers")
        self.pub_markers = self.create_publisher(MarkerArray, "/hopper/markers", 10)
        # both offer liveliness: a lockstep plant watches this process through /hopper/events
        self.pub_state = HotPublisher(self.create_publisher(HopperState, "/hopper/state",
                                                            stream_qos(lease)))
        self.pub_event = self.create_publisher(PhaseEvent, "/hopper/events", stream_qos(lease))
        # the sensor stream is the hot path: served outside the executor (hopper_runtime.loop),
        # and taken and sent as CDR bytes (hopper_runtime.wire)
        self.hot_subscriptions = [self.create_subscription(
            LegSensors, "/hopper/sensors", self.on_sensors, QOS, raw=True)]

    def on_sensors(self, data: bytes) -> None:
        """Sensor sample (LegSensors CDR) -> filtered state and phase events, stamped with the
        sample's stamp and frame."""
        if self.hold.holds(self.pub_state):  # every reader of the first answer listens first
            return
        sec, nanosec, frame, z, p, _omega, _leg, torque, _commanded = SENSORS.decode(data)
        t = sec + nanosec * 1e-9
        if t == self.core.t_prev:  # sent again (hopper_sim.plant_node): the same answer again
            self.pub_state.publish(self.last_state)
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
        self.last_state = STATE.encode(sec, nanosec, frame, int(est.phase), est.z, est.zdot,
                                       est.p, est.pdot, est.hop)
        self.pub_state.publish(self.last_state)
        if self.markers_due.due(t) and self.pub_markers.get_subscription_count():
            parts = self.figure.parts(est.z, est.p, stance=est.phase == HopperState.STANCE)
            header = Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=self.frame)
            self.pub_markers.publish(MarkerArray(markers=[
                _marker(i, part, header) for i, part in enumerate(parts)]))


SHAPES = {"box": Marker.CUBE, "cylinder": Marker.CYLINDER, "helix": Marker.LINE_STRIP}


def _marker(i: int, part: Part, header: Header) -> Marker:
    """One part of the leg figure as a marker in the fixed frame (no TF needed)."""
    m = Marker(header=header, ns="hopper", id=i, type=SHAPES[part.shape], action=Marker.ADD)
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA(r=part.rgba[0], g=part.rgba[1], b=part.rgba[2], a=part.rgba[3])
    if part.shape == "helix":
        m.scale.x = 0.006  # line width
        m.points = [Point(x=x, y=y, z=z) for x, y, z in part.points]
    else:
        m.pose.position.z = 0.5 * (part.bottom + part.top)
        m.scale.x, m.scale.y = part.size
        m.scale.z = max(part.top - part.bottom, 1e-4)
    return m


def main(args: list[str] | None = None) -> None:
    spin(Estimator, args)
