"""The ODrive over CANSimple (firmware 0.6) on python-can: the same :class:`MotorController`
interface as the ASCII one, so the driver core and its safety rules are the same.

The board sends its heartbeat and encoder estimates by itself; a thread of python-can's
``Notifier`` keeps the newest frame of each kind. A heartbeat that stops is a lost link. Axis 0
(the motor) is node ``node_id``, the body's height encoder node ``node_id + 1``. Properties
without a CANSimple message (the watchdog, the encoder message rate, the torque constant, the
velocity limit's options) go through RxSdo/TxSdo by the endpoint ids of the board's
``flat_endpoints.json`` (odrivetool provides it for the board's firmware; ``./hopper emulate
--endpoints FILE`` writes the emulated board's)."""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hopper_hw import odrive_ascii as oa
from hopper_hw import odrive_can as ocan
from hopper_hw.motor import (
    DeviceStatus,
    LinkError,
    MotorController,
    Reading,
    check_firmware,
    refused,
)

AXIS0, AXIS1 = 0, 1


class CanLink:
    """A python-can bus with the newest frame of each (axis, command) kept by a listener
    thread; waits are on a condition the listener signals."""

    MAX_CYCLES = 8  # device cycles kept for a driver that was late (8 ms at 1 kHz)
    PAIR_WINDOW = 0.0005  # s, half the estimates' 1 ms period: farther apart, not one cycle
    MAX_ECHOES = 64  # torque frames' echoes kept until the driver takes them
    # the interfaces that hand a sender its own frames, each at the time it went out:
    # SocketCAN when asked (CAN_RAW_RECV_OWN_MSGS: a controller with IFF_ECHO echoes a frame
    # once it was sent on the bus, the kernel otherwise as it queues it), python-can's
    # virtual bus when asked, udp_multicast always (the multicast loop)
    ECHOING = ("socketcan", "virtual", "udp_multicast")

    def __init__(self, interface: str, channel: str, node_id: int, bus: Any = None) -> None:
        if not 0 <= node_id <= 62:
            raise ValueError(f"node_id = {node_id}: allowed range is [0, 62] (the body "
                             "encoder is node_id + 1)")
        self.interface, self.channel, self.node_id = interface, channel, node_id
        self.bus: Any = bus  # given: a bus someone else opened (tests), kept open
        self._own = bus is None
        self.notifier: Any = None
        self.cond = threading.Condition()
        self.latest: dict[tuple[int, int], tuple[bytes, float]] = {}
        self.sdo: dict[tuple[int, int], tuple[bytes, float]] = {}  # (axis, endpoint)
        self.counts = {"frames_in": 0, "frames_out": 0, "send_failed": 0}
        self.on_estimate: Callable[[], None] | None = None  # called at each cycle's pair
        # the device cycles not yet taken, oldest first: (motor estimate, body estimate,
        # the motor estimate's kernel receive time [wall ns] and arrival [monotonic s], and
        # how long after the body's it came [s])
        self.cycles: deque[tuple[bytes, bytes, int, float, float]] = deque()
        self.cycles_dropped = 0  # cycles pushed out of a full queue (never taken)
        self.unpaired = 0  # estimates whose partner of the cycle was lost (never taken)
        # this cycle's so far, by axis: (data, kernel ns, arrival, the time they are paired by)
        self.partial: dict[int, tuple[bytes, int, float, float]] = {}
        # the motor node's Set_Input_Torque frames seen on the bus, this driver's own echoed
        # back (data, kernel receive time [wall ns]), oldest first; udp_multicast hands every
        # sender its frames back, SocketCAN and python-can's virtual bus when asked to
        self.echoes: deque[tuple[bytes, int]] = deque(maxlen=self.MAX_ECHOES)
        self.echoed = (interface in self.ECHOING if bus is None else
                       bool(getattr(bus, "receive_own_messages", interface == "udp_multicast")))

    def open(self) -> None:
        import can

        if self._own:
            try:
                own: dict[str, Any] = ({"receive_own_messages": True}
                                       if self.interface in ("socketcan", "virtual") else {})
                self.bus = can.Bus(interface=self.interface, channel=self.channel, **own)
            except (can.CanError, OSError, ValueError, ImportError) as exc:
                self.bus = None
                raise LinkError(f"cannot open CAN {self.interface} {self.channel}: "
                                f"{exc}") from exc
        with self.cond:
            self.latest.clear()
            self.sdo.clear()
            self.cycles.clear()
            self.partial.clear()
            self.echoes.clear()
        self.notifier = can.Notifier(self.bus, [self._on_frame], timeout=0.05)

    def close(self) -> None:
        if self.notifier is not None:
            self.notifier.stop()
            self.notifier = None
        if self._own and self.bus is not None:
            self.bus.shutdown()
            self.bus = None

    def _on_frame(self, msg: Any) -> None:
        if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
            return
        node, cmd = ocan.split_id(msg.arbitration_id)
        axis = node - self.node_id
        if axis not in (AXIS0, AXIS1):
            return
        now, data = time.monotonic(), bytes(msg.data)
        # the frame's kernel receive time [wall ns] (SocketCAN and udp_multicast give it, in
        # python-can's epoch seconds; 0: none)
        ns = int(msg.timestamp * 1e9) if msg.timestamp else 0
        with self.cond:
            self.counts["frames_in"] += 1
            self.latest[(axis, cmd)] = (data, now)
            if cmd == ocan.TX_SDO and len(data) >= 4:
                self.sdo[(axis, ocan.decode_sdo(data)[1])] = (data[4:], now)
            whole = False
            if cmd == ocan.SET_INPUT_TORQUE and axis == AXIS0:
                self.echoes.append((data, ns))
            elif cmd == ocan.GET_ENCODER_ESTIMATES:
                # a sample needs both: the motor's estimate and the body's of the same cycle
                # (the board sends them one after the other; two boards, each in its own
                # time); stamped with the motor frame's kernel receive time. A frame carries no
                # cycle count, so the two are paired by their receive times: one whose
                # partner came more than PAIR_WINDOW apart lost it on the way (else each
                # later pair would join a motor estimate to the body's of the cycle before,
                # off by a millisecond of motion, until another loss set them right)
                at = ns * 1e-9 if ns else now
                other = self.partial.get(AXIS1 - axis)
                if other is not None and abs(at - other[3]) > self.PAIR_WINDOW:
                    del self.partial[AXIS1 - axis]
                    self.unpaired += 1
                if axis in self.partial:
                    self.unpaired += 1
                self.partial[axis] = (data, ns, now, at)
                if len(self.partial) == 2:
                    (m, ns, t, at_m), (b, _, _, at_b) = self.partial[AXIS0], self.partial[AXIS1]
                    self.partial.clear()
                    if len(self.cycles) == self.MAX_CYCLES:
                        self.cycles.popleft()
                        self.cycles_dropped += 1
                    self.cycles.append((m, b, ns, t, at_m - at_b))
                    whole = True
            self.cond.notify_all()
        if whole and self.on_estimate:
            self.on_estimate()

    def take_cycle(self, timeout: float) -> tuple[bytes, bytes, int, float, float] | None:
        """The oldest cycle not yet taken, waiting up to ``timeout`` s for one; None if none
        came."""
        end = time.monotonic() + timeout
        with self.cond:
            while not self.cycles:
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)
            return self.cycles.popleft()

    def pending(self) -> int:
        with self.cond:
            return len(self.cycles)

    def take_echoes(self) -> list[tuple[bytes, int]]:
        with self.cond:
            got = list(self.echoes)
            self.echoes.clear()
        return got

    def send(self, axis: int, cmd: int, data: bytes = b"", remote: bool = False) -> None:
        import can

        if self.bus is None:
            raise LinkError("CAN bus not open")
        msg = can.Message(arbitration_id=ocan.arbitration_id(self.node_id + axis, cmd),
                          data=data, is_extended_id=False, is_remote_frame=remote,
                          dlc=8 if remote else len(data))
        try:
            self.bus.send(msg, timeout=0.01)
        except can.CanError as exc:
            self.counts["send_failed"] += 1
            raise LinkError(f"CAN send failed: {exc}") from exc
        self.counts["frames_out"] += 1

    def newest(self, axis: int, cmd: int) -> tuple[bytes, float] | None:
        with self.cond:
            return self.latest.get((axis, cmd))

    def wait(self, key: tuple[int, int], after: float, timeout: float) -> bytes | None:
        """The data of frame ``key`` = (axis, command) received after monotonic time ``after``,
        waiting up to ``timeout`` s; None if none came."""
        return self._wait(self.latest, key, after, timeout)

    def wait_sdo(self, key: tuple[int, int], after: float, timeout: float) -> bytes | None:
        """:meth:`wait` for the SDO reply ``key`` = (axis, endpoint id)."""
        return self._wait(self.sdo, key, after, timeout)

    def _wait(self, table: dict, key: tuple[int, int], after: float,
              timeout: float) -> bytes | None:
        end = time.monotonic() + timeout
        with self.cond:
            while True:
                got = table.get(key)
                if got is not None and got[1] > after:
                    return got[0]
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)


def load_endpoints(path: str) -> dict[str, tuple[int, str]]:
    """``flat_endpoints.json`` -> {property path: (endpoint id, type)}; a clear error when it
    cannot be read."""
    try:
        data = json.loads(Path(path).read_text())
        return {k: (int(v["id"]), str(v["type"])) for k, v in data["endpoints"].items()}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"endpoints = {path!r}: not a readable flat_endpoints.json "
                         f"({exc})") from exc


class ODriveCan(MotorController):
    SUPPORTED = (((0, 6, 11), (0, 6, 11)),)
    sends_cycles = True       # the estimates come every ENCODER_RATE_MS: on_estimate
    ARM_TIMEOUT = 0.2         # s, as over ASCII
    REPLY_TIMEOUT = 0.05      # s, for an answer the driver asked for
    HEARTBEAT_TIMEOUT = 0.35  # s: over three heartbeats (100 ms) missed is a lost link
    ENCODER_RATE_MS = 1       # the estimates every millisecond: one per control period
    STALE_ESTIMATE = 0.02     # s: older than this, a reading is refused

    @property
    def on_estimate(self) -> Callable[[], None] | None:
        """Called from the bus's receive thread once both nodes' estimates of a cycle are in
        (the driver node ticks on it: one sample per device cycle)."""
        return self.link.on_estimate

    @on_estimate.setter
    def on_estimate(self, fn: Callable[[], None] | None) -> None:
        self.link.on_estimate = fn

    def __init__(self, link: CanLink, endpoints: str) -> None:
        self.link = link
        self.endpoints_path = endpoints
        self.endpoints: dict[str, tuple[int, str]] = {}
        # stale_reads: no new cycle when asked; estimates_skipped: cycles never read (too old,
        # or pushed out of the queue); estimates_unpaired: ones whose partner was lost
        self.counts = {"stale_reads": 0, "estimates_skipped": 0, "estimates_unpaired": 0,
                       "sdo_timeouts": 0}
        self.dropped_seen = 0

    # plumbing -----------------------------------------------------------------------------------
    def _sdo_id(self, name: str) -> tuple[int, str]:
        if name not in self.endpoints:
            raise oa.ProtocolError(f"{name} is not in {self.endpoints_path}: the endpoints "
                                   "file does not belong to this board's firmware")
        return self.endpoints[name]

    def read_property(self, axis: int, name: str) -> object:
        endpoint, kind = self._sdo_id(name)
        t = time.monotonic()
        self.link.send(axis, ocan.RX_SDO, ocan.encode_sdo(ocan.SDO_READ, endpoint, kind))
        raw = self.link.wait_sdo((axis, endpoint), t, self.REPLY_TIMEOUT)
        if raw is None:
            self.counts["sdo_timeouts"] += 1
            raise oa.ProtocolError(f"no TxSdo answer for {name} (node "
                                   f"{self.link.node_id + axis})")
        return ocan.sdo_value(raw, kind)

    def write_property(self, axis: int, name: str, value: object) -> None:
        """RxSdo write, then read it back (a write is not answered)."""
        endpoint, kind = self._sdo_id(name)
        self.link.send(axis, ocan.RX_SDO, ocan.encode_sdo(ocan.SDO_WRITE, endpoint, kind, value))
        back = self.read_property(axis, name)
        ok = (math.isclose(float(back), float(value), rel_tol=1e-6, abs_tol=1e-6)  # type: ignore
              if kind == "float" else back == value)
        if not ok:
            raise oa.ProtocolError(f"{name}: wrote {value!r}, reads back {back!r}")

    def ask(self, axis: int, cmd: int) -> bytes:
        """A remote frame for ``cmd``, and its answer."""
        t = time.monotonic()
        self.link.send(axis, cmd, remote=True)
        data = self.link.wait((axis, cmd), t, self.REPLY_TIMEOUT)
        if data is None:
            raise oa.ProtocolError(f"no answer to command 0x{cmd:02x} from node "
                                   f"{self.link.node_id + axis}")
        return data

    def heartbeat(self, axis: int = AXIS0) -> ocan.Heartbeat:
        got = self.link.newest(axis, ocan.HEARTBEAT)
        if got is None or time.monotonic() - got[1] > self.HEARTBEAT_TIMEOUT:
            raise LinkError(f"no heartbeat from node {self.link.node_id + axis} for "
                            f"{self.HEARTBEAT_TIMEOUT} s")
        return ocan.decode_heartbeat(got[0])

    # interface ----------------------------------------------------------------------------------
    def open(self) -> None:
        if not self.endpoints:
            self.endpoints = load_endpoints(self.endpoints_path)
        self.link.open()
        for axis in (AXIS0, AXIS1):  # both nodes on the bus, heard from
            if self.link.wait((axis, ocan.HEARTBEAT), 0.0, self.HEARTBEAT_TIMEOUT) is None:
                self.link.close()
                raise LinkError(f"no heartbeat from node {self.link.node_id + axis} on CAN "
                                f"{self.link.interface} {self.link.channel}")

    def close(self) -> None:
        self.link.close()

    def firmware(self) -> tuple[int, int, int]:
        return ocan.decode_version(self.ask(AXIS0, ocan.GET_VERSION))

    def configure(self, torque_limit: float, watchdog_timeout: float,
                  velocity_limit: float) -> None:
        check_firmware(self.firmware(), self.SUPPORTED, "CANSimple")
        self.link.send(AXIS0, ocan.SET_CONTROLLER_MODE, ocan.encode_u32s(
            oa.CONTROL_MODE_TORQUE_CONTROL, 1))  # torque control, passthrough input
        kt = float(self.read_property(AXIS0, "axis0.config.motor.torque_constant"))  # type: ignore
        if not kt > 0:
            raise oa.ProtocolError(f"axis0.config.motor.torque_constant reads {kt}: set the "
                                   "motor's torque constant on the board first")
        current = float(torque_limit) / kt
        self.link.send(AXIS0, ocan.SET_LIMITS, ocan.encode_two_floats(velocity_limit, current))
        for name, want in (("axis0.controller.config.vel_limit", velocity_limit),
                           ("axis0.config.motor.current_soft_max", current)):
            back = float(self.read_property(AXIS0, name))  # type: ignore
            if not math.isclose(back, want, rel_tol=1e-6):
                raise oa.ProtocolError(f"Set_Limits: {name} reads {back}, {want} sent")
        self.write_property(AXIS0, "axis0.controller.config.enable_torque_mode_vel_limit", True)
        self.write_property(AXIS0, "axis0.controller.config.enable_overspeed_error", True)
        for axis in (AXIS0, AXIS1):
            self.write_property(axis, "axis0.config.can.encoder_msg_rate_ms",
                                self.ENCODER_RATE_MS)
        self.write_property(AXIS0, "axis0.config.watchdog_timeout", float(watchdog_timeout))
        # an enabled watchdog that nothing feeds expires, in idle too: enabled only to arm
        self.write_property(AXIS0, "axis0.config.enable_watchdog", False)
        self.dropped_seen = self.link.cycles_dropped  # (cycles that came while configuring)

    def arm(self) -> dict:
        """Feed (any frame), enable the watchdog, clear the errors, request closed loop, then
        ask for heartbeats (each a feed) until the board is in closed loop or ARM_TIMEOUT."""
        cleared = self.status().errors
        self.set_torque(0.0)
        self.write_property(AXIS0, "axis0.config.enable_watchdog", True)
        self.link.send(AXIS0, ocan.CLEAR_ERRORS, bytes([0]))
        self.set_torque(0.0)
        self.link.send(AXIS0, ocan.SET_AXIS_STATE,
                       ocan.encode_u32s(oa.AXIS_STATE_CLOSED_LOOP_CONTROL))
        end = time.monotonic() + self.ARM_TIMEOUT
        state, result = -1, None
        while time.monotonic() < end:
            try:
                hb = ocan.decode_heartbeat(self.ask(AXIS0, ocan.HEARTBEAT))
            except oa.ProtocolError:
                continue
            state, result = hb.axis_state, hb.procedure_result
            if state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
                return cleared
            time.sleep(0.002)
        errors = self.status().errors
        self.disarm()
        raise refused(state, errors, result, self.ARM_TIMEOUT)

    def disarm(self) -> None:
        self.set_torque(0.0)
        self.link.send(AXIS0, ocan.SET_AXIS_STATE, ocan.encode_u32s(oa.AXIS_STATE_IDLE))
        self.write_property(AXIS0, "axis0.config.enable_watchdog", False)

    def set_torque(self, torque: float) -> bytes | None:
        data = ocan.encode_torque(torque)
        self.link.send(AXIS0, ocan.SET_INPUT_TORQUE, data)
        return data if self.link.echoed else None

    def torque_echoes(self) -> list[tuple[bytes, int]]:
        return [(d, ns) for d, ns in self.link.take_echoes() if ns]

    def read(self) -> Reading | None:
        """The oldest device cycle not yet taken (both nodes' estimates of it), waiting up to
        2 ms for one: every cycle is one sample, also after the driver was late (a cycle
        older than STALE_ESTIMATE is dropped, counted in ``estimates_skipped``); None when
        none came. Stamped with the motor estimate's receive time."""
        self.heartbeat(AXIS0)  # a lost link raises
        while True:
            cycle = self.link.take_cycle(0.002)
            if cycle is None:
                got = self.link.newest(AXIS0, ocan.GET_ENCODER_ESTIMATES)
                if got is None or time.monotonic() - got[1] > self.STALE_ESTIMATE:
                    raise oa.ProtocolError("no fresh encoder estimates")
                self.counts["stale_reads"] += 1
                return None
            if time.monotonic() - cycle[3] <= self.STALE_ESTIMATE:
                break
            self.counts["estimates_skipped"] += 1
        dropped = self.link.cycles_dropped
        self.counts["estimates_skipped"] += dropped - self.dropped_seen
        self.dropped_seen = dropped
        self.counts["estimates_unpaired"] = self.link.unpaired
        pos, vel = ocan.decode_two_floats(cycle[0], "Get_Encoder_Estimates")
        bpos, bvel = ocan.decode_two_floats(cycle[1], "Get_Encoder_Estimates")
        # the body's estimate carried to the motor's receive time with its own velocity (two
        # boards: each sends in its own time)
        return Reading(pos, vel, bpos + bvel * cycle[4], bvel, cycle[2])

    def pending(self) -> int:
        """Device cycles received and not yet read."""
        return self.link.pending()

    def status(self) -> DeviceStatus:
        hb, body = self.heartbeat(AXIS0), self.heartbeat(AXIS1)
        errors = {n: c for n, c in (("axis0.active_errors", hb.active_errors),
                                    ("axis1.active_errors", body.active_errors)) if c}
        if hb.axis_state != oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
            got = self.link.newest(AXIS0, ocan.GET_ERROR)
            self.link.send(AXIS0, ocan.GET_ERROR, remote=True)  # answered by the next status
            if got is not None:
                reason = ocan.decode_u32s(got[0], 2, "Get_Error")[1]
                if reason:
                    errors["axis0.disarm_reason"] = reason
        return DeviceStatus(hb.axis_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL, errors)
