"""The emulated board's CANSimple side (pure: the caller gives it frames and the wall time;
:mod:`hopper_hw.emulator` puts it on a python-can bus). The same firmware model as the ASCII
side (:class:`hopper_hw.device.Device`: watchdog, state machine, limits, errors) is behind it.

Axis ``i`` answers at node id ``node_id + i``: axis 0 is the leg's motor; axis 1, the body's
height encoder, stands for a second board (0.6 boards have one axis each) left idle.

How the board answers, and where that comes from:

- every frame addressed to an axis feeds its watchdog (0.5.6: can_simple.cpp:60 feeds before
  it looks at the command; 0.6's source is not public, and the same is assumed);
- Get_Version, Get_Error, Get_Encoder_Estimates are answered when asked for by a remote frame
  or a frame without data (can_simple.cpp:73, :94: ``msg.rtr || msg.len == 0``);
- the heartbeat and the encoder estimates are also sent cyclically, every
  ``config.can.heartbeat_msg_rate_ms`` (100 ms) and ``encoder_msg_rate_ms`` (10 ms) (the
  0.5.6 defaults, MotorControl/axis.hpp:57-58, sent by the periodic table at
  can_simple.cpp:409-411);
- Set_Axis_State writes ``requested_state`` (taken up on the next poll, as over ASCII:
  can_simple.cpp:227); Set_Input_Torque writes ``input_torque`` (:287), Set_Controller_Mode
  the control mode (:292), Set_Limits the velocity limit and the current limit (:298-299);
  Clear_Errors clears every error of the board (:387);
- RxSdo reads or writes a property by its endpoint id; a read is answered by TxSdo, a write
  with nothing. The ids are the board's ``flat_endpoints.json`` (:func:`endpoints_json` writes
  this board's, as odrivetool gives a real board's).

The emulator's own choices: a frame of the wrong length is ignored; a torque that is not
finite disarms, as over ASCII.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass

from hopper_hw import odrive_ascii as oa
from hopper_hw import odrive_can as ocan
from hopper_hw.device import Device

# the properties this board has endpoint ids for: (name under axis0., type, writable)
ENDPOINTS = (("config.enable_watchdog", "bool"), ("config.watchdog_timeout", "float"),
             ("controller.config.vel_limit", "float"),
             ("controller.config.enable_torque_mode_vel_limit", "bool"),
             ("controller.config.enable_overspeed_error", "bool"),
             ("controller.config.vel_limit_tolerance", "float"),
             ("config.motor.current_soft_max", "float"),
             ("config.motor.torque_constant", "float"),
             ("config.can.encoder_msg_rate_ms", "uint32"),
             ("config.can.heartbeat_msg_rate_ms", "uint32"),
             ("current_state", "uint8"), ("active_errors", "uint32"),
             ("disarm_reason", "uint32"), ("procedure_result", "uint8"))
FIRST_ID = 100  # the ids are the board's own; these are this emulator's


def endpoint_ids() -> dict[str, tuple[int, str]]:
    """``axis0.<name>`` -> (endpoint id, type) of this board."""
    return {f"axis0.{name}": (FIRST_ID + i, kind) for i, (name, kind) in enumerate(ENDPOINTS)}


def endpoints_json(firmware: tuple[int, int, int]) -> str:
    """This board's ``flat_endpoints.json``: ``{"endpoints": {path: {"id", "type"}}}``."""
    return json.dumps({"fw_version": ".".join(map(str, firmware)),
                       "endpoints": {k: {"id": i, "type": t}
                                     for k, (i, t) in endpoint_ids().items()}}, indent=1)


@dataclass
class Frame:
    arbitration_id: int
    data: bytes
    remote: bool = False


class CanBoard:
    def __init__(self, device: Device, node_id: int = 0) -> None:
        if not device.v06:
            raise ValueError("CANSimple is emulated for firmware 0.6 (its message set: "
                             "Get_Version, Get_Error, RxSdo); use --firmware 0.6.11")
        if not 0 <= node_id <= 0x3F - (len(device.axes) - 1):
            raise ValueError(f"node_id = {node_id}: allowed range is [0, "
                             f"{0x3F - len(device.axes) + 1}] (axis 1 answers at node_id + 1)")
        self.device, self.node_id = device, node_id
        self.by_id = {i: (name, kind) for name, (i, kind) in endpoint_ids().items()}
        self.last_heartbeat = [-math.inf] * len(device.axes)
        self.last_encoder = [-math.inf] * len(device.axes)
        # when axis i's frame made now will be on the wire (the emulator's clock and its own
        # delay to the send: emulator.serve_can), an encoder estimate is of that moment,
        # carried on from the model's with its velocity; None: of the model's time
        self.leave: Callable[[int], float] | None = None
        self.left = [0.0] * len(device.axes)  # the time each axis's last estimate is of
        self.counts = {"frames_in": 0, "frames_out": 0, "ignored": 0}

    def _frame(self, axis: int, cmd: int, data: bytes) -> Frame:
        self.counts["frames_out"] += 1
        return Frame(ocan.arbitration_id(self.node_id + axis, cmd), data)

    def _heartbeat(self, i: int) -> Frame:
        a = self.device.axes[i]
        return self._frame(i, ocan.HEARTBEAT, ocan.encode_heartbeat(ocan.Heartbeat(
            self.device.active_errors(a), a.current_state, a.procedure_result, False)))

    def _encoder(self, i: int) -> Frame:
        t = self.device.t_phys
        self.left[i] = self.leave(i) if self.leave is not None else t
        pos, vel = self.device.feedback(i, self.left[i] - t)
        return self._frame(i, ocan.GET_ENCODER_ESTIMATES, ocan.encode_two_floats(pos, vel))

    def handle(self, frame: Frame, now: float) -> list[Frame]:
        """One frame from the bus at wall time ``now``: the frames the board answers."""
        dev = self.device
        dev.advance(now)
        node, cmd = ocan.split_id(frame.arbitration_id)
        i = node - self.node_id
        if not 0 <= i < len(dev.axes):
            return []  # another node's
        self.counts["frames_in"] += 1
        a = dev.axes[i]
        a.feed(now)  # every frame to the axis (can_simple.cpp:60)
        data, ask = bytes(frame.data), frame.remote or len(frame.data) == 0
        try:
            if cmd == ocan.GET_VERSION and ask:
                return [self._frame(i, cmd, ocan.encode_version(dev.config.firmware))]
            if cmd == ocan.HEARTBEAT and ask:
                return [self._heartbeat(i)]
            if cmd == ocan.GET_ERROR and ask:
                return [self._frame(i, cmd, ocan.encode_u32s(dev.active_errors(a),
                                                             a.disarm_reason))]
            if cmd == ocan.GET_ENCODER_ESTIMATES and ask:
                return [self._encoder(i)]
            if cmd == ocan.SET_AXIS_STATE:
                dev._request_state(a, ocan.decode_u32s(data, 1, "Set_Axis_State")[0], now)
            elif cmd == ocan.SET_INPUT_TORQUE:
                tau = ocan.decode_torque(data)
                dev.counts["torque_commands"] += 1
                if math.isfinite(tau):
                    a.input_torque = tau
                else:
                    a.input_torque = 0.0
                    a.error |= oa.AXIS_ERROR_CONTROLLER_FAILED
                    a.controller_error |= oa.CONTROLLER_ERROR_INVALID_INPUT_MODE
            elif cmd == ocan.SET_CONTROLLER_MODE:
                a.control_mode = ocan.decode_u32s(data, 2, "Set_Controller_Mode")[0]
            elif cmd == ocan.SET_LIMITS:
                a.vel_limit, a.current_lim = ocan.decode_two_floats(data, "Set_Limits")
            elif cmd == ocan.CLEAR_ERRORS:
                dev.clear_errors()
            elif cmd == ocan.ESTOP:
                a.error |= oa.AXIS_ERROR_ESTOP_REQUESTED
            elif cmd == ocan.RX_SDO:
                return self._sdo(i, data)
            else:
                self.counts["ignored"] += 1
        except ocan.CanProtocolError:
            self.counts["ignored"] += 1
        dev.advance(now)  # a latched error disarms on this tick
        return []

    def _sdo(self, i: int, data: bytes) -> list[Frame]:
        op, endpoint, raw = ocan.decode_sdo(data)
        if endpoint not in self.by_id:
            self.counts["ignored"] += 1
            return []
        name, kind = self.by_id[endpoint]
        spec = self.device.field(name.removeprefix("axis0."))
        if spec is None:
            self.counts["ignored"] += 1
            return []
        attr, cast, writable = spec
        a = self.device.axes[i]
        if op == ocan.SDO_WRITE:
            if writable:
                setattr(a, attr, cast(ocan.sdo_value(raw, kind)))
            return []
        value = cast(self.device.get(a, attr))
        return [self._frame(i, ocan.TX_SDO, bytes([0]) + endpoint.to_bytes(2, "little")
                            + bytes([0]) + ocan.encode_sdo(ocan.SDO_WRITE, 0, kind, value)[4:])]

    def _cyclic_slots(self):
        """(axis, rate [ms], its list of last send times, frame maker) of every cyclic message
        that is on (rate above 0 ms): each axis's heartbeat and encoder estimates."""
        for i, a in enumerate(self.device.axes):
            for rate_ms, last, make in ((a.heartbeat_msg_rate_ms, self.last_heartbeat,
                                         self._heartbeat),
                                        (a.encoder_msg_rate_ms, self.last_encoder,
                                         self._encoder)):
                if rate_ms > 0:
                    yield i, rate_ms, last, make

    def cyclic(self, now: float) -> list[Frame]:
        """The frames due by ``now``: each axis's heartbeat and encoder estimates at their
        configured rates (0 ms: not sent), each made at its own time on the rate's grid, as
        the firmware's millisecond timer keeps it (can_simple.cpp:425-427: a message goes
        when the tick has moved on by its rate, with the control loop's latest estimate).
        The model is brought to each due time in turn, so an estimate is of the moment the
        board's timer sent it, however late this process gets to it; a tick missed while
        the process did not run is skipped, as the firmware sends one message, not a burst.
        (Until one is due nothing leaves the board, and the next advance takes the same
        1 ms steps, each with its control tick.)"""
        due = []
        for i, rate_ms, last, make in self._cyclic_slots():
            rate = rate_ms * 1e-3
            if last[i] == -math.inf:
                at = now  # the first: the grid's phase from here
            elif now - last[i] >= rate - 1e-9:
                at = last[i] + rate * math.floor((now - last[i]) / rate + 1e-9)
            else:
                continue
            due.append((at, i, last, make))
        out = []
        for at, i, last, make in sorted(due, key=lambda d: d[0]):
            self.device.advance(at)
            last[i] = at
            out.append(make(i))
        return out

    def next_due(self) -> float:
        """Wall time of the next cyclic frame."""
        return min((last[i] + rate_ms * 1e-3 for i, rate_ms, last, _ in self._cyclic_slots()),
                   default=math.inf)
