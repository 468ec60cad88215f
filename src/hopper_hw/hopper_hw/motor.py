"""The motor-controller interface the driver uses, and its ODrive ASCII implementation.

Another controller (a brushed-motor amplifier, moteus, EPOS) is added by implementing
:class:`MotorController`; the driver node only calls these methods.
"""

from __future__ import annotations

import math
import os
import select
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from hopper_hw import odrive_ascii as oa
from hopper_sim.params import ParameterError


class LinkError(Exception):
    """The port is gone or failing: the driver goes safe and reconnects."""


@dataclass(frozen=True)
class Reading:
    motor_turns: float   # turns of the motor (axis 0)
    motor_vel: float     # turns/s
    body_turns: float    # turns of the body-height encoder (axis 1)
    body_vel: float      # turns/s
    stamp_ns: int = 0    # wall ns the reading is of, where the transport says (CAN: the
    #                      frame's receive time); 0: the middle of the driver's read exchange


@dataclass(frozen=True)
class DeviceStatus:
    armed: bool           # the motor axis is in closed-loop torque control
    errors: dict          # field -> code, only the non-zero ones
    truncated: tuple = ()  # fields whose code the firmware may have cut (9 characters)


class MotorController(ABC):
    # a board that sends its cycles by itself (CAN's cyclic estimates) says so, and has an
    # ``on_estimate`` callback the driver ticks on; a board read on request is ticked by a timer
    sends_cycles = False

    @abstractmethod
    def open(self) -> None: ...

    @abstractmethod
    def close(self) -> None: ...

    @abstractmethod
    def configure(self, torque_limit: float, watchdog_timeout: float,
                  velocity_limit: float) -> None:
        """Check the firmware, then torque control, the device's torque limit [Nm], its
        velocity limit [turn/s] and its watchdog's timeout [s], the watchdog left disabled
        (nothing feeds it yet). Raises ProtocolError when the device does not take one."""

    @abstractmethod
    def arm(self) -> dict:
        """Enter closed-loop torque control with the watchdog enabled; returns the errors
        cleared. Raises ProtocolError, with the reason, when the device refuses."""

    @abstractmethod
    def disarm(self) -> None: ...

    @abstractmethod
    def set_torque(self, torque: float) -> bytes | None:
        """Send a torque [Nm] (finite, already limited by the driver); feeds the watchdog.
        Returns the bytes the transport will echo once the command is on the wire (see
        :meth:`torque_echoes`), or None where it gives no echo."""

    def torque_echoes(self) -> list[tuple[bytes, int]]:
        """The torque commands seen on the wire since the last call, in order: (the bytes
        :meth:`set_torque` returned, wall ns of the frame's kernel receive time). A CAN bus
        hands a sender its own frames back with the time they went out, which is when the
        board took them; a serial port gives nothing."""
        return []

    @abstractmethod
    def read(self) -> Reading | None:
        """The encoders now; None where the device has nothing new since the last reading
        (a board that sends its estimates by itself)."""

    @abstractmethod
    def status(self) -> DeviceStatus: ...

    def pending(self) -> int:
        """Device cycles received and not yet read (a board that sends its estimates by
        itself keeps them); 0 for a device that is read on request."""
        return 0


WRITE_LIMIT = 0.05  # s a port may go on taking nothing of a request before the link is failed


class SerialLink:
    """Lines over a serial port (pyserial): write a request, read one reply line."""

    def __init__(self, port: str, baudrate: int = 115200, timeout: float = 0.01) -> None:
        self.port, self.baudrate, self.timeout = port, baudrate, timeout
        self.ser: Any = None  # a serial.Serial once open

    def open(self) -> None:
        import serial

        try:
            self.ser = serial.Serial(self.port, self.baudrate, timeout=self.timeout)
        except (serial.SerialException, OSError) as exc:
            self.ser = None
            raise LinkError(f"cannot open {self.port}: {exc}") from exc

    def close(self) -> None:
        if self.ser is not None:
            try:
                self.ser.close()
            except OSError:
                pass
        self.ser = None

    def write(self, data: bytes) -> None:
        """All of ``data``; LinkError where the port takes none of what is left of it for
        :data:`WRITE_LIMIT` (the device no longer reads). Written here on the port's
        descriptor, which pyserial opens non-blocking: pyserial's own ``write`` with a
        ``write_timeout`` looks at its clock after a write that went through, and fails it when
        the thread was held up that long meanwhile, as a busy host holds it (pyserial issue
        #281), which would disarm the leg for a request that reached the device."""
        if self.ser is None:
            raise LinkError("port not open")
        view = memoryview(data)
        deadline = None
        try:
            fd = self.ser.fileno()
            while view:
                try:
                    took = os.write(fd, view)
                except BlockingIOError:  # the port's buffer is full
                    took = 0
                view = view[took:]
                if view:
                    now = time.monotonic()
                    if took or deadline is None:  # the limit counts from the last progress
                        deadline = now + WRITE_LIMIT
                    if not select.select([], [fd], [], max(deadline - now, 0.0))[1]:
                        raise LinkError(f"write to {self.port} failed: the port took none of "
                                        f"{len(view)} bytes for {WRITE_LIMIT:g} s")
        except OSError as exc:
            raise LinkError(f"write to {self.port} failed: {exc}") from exc

    def readline(self) -> bytes:
        """One line, or b'' on timeout."""
        import serial

        if self.ser is None:
            raise LinkError("port not open")
        try:
            return self.ser.read_until(b"\n")
        except (serial.SerialException, OSError, TypeError) as exc:
            raise LinkError(f"read from {self.port} failed: {exc}") from exc

    def flush_input(self) -> None:
        import serial

        if self.ser is not None:
            try:
                self.ser.reset_input_buffer()
            except (serial.SerialException, OSError) as exc:
                raise LinkError(f"{self.port}: {exc}") from exc


class ODriveAscii(MotorController):
    """ODrive 0.5.x and 0.6 over its ASCII protocol; every request carries a checksum, so a
    reply is only accepted with a valid one, and a lost or garbled reply is counted and
    resynced. The property map is picked from the firmware version read at connect."""

    ERROR_FIELDS = ("axis0.error", "axis0.motor.error", "axis0.encoder.error",
                    "axis0.controller.error", "axis1.error", "axis1.encoder.error")
    # 0.6: the errors are axis0.active_errors and disarm_reason (ODriveError bits), the
    # per-component error field is "0.6.0 legacy" (odrive 0.6.11 utils.py:146-149)
    ERROR_FIELDS_06 = ("axis0.active_errors", "axis0.disarm_reason", "axis1.active_errors")

    def __init__(self, link: SerialLink) -> None:
        self.link = link
        self.counts = {"requests": 0, "bad_replies": 0, "lost_replies": 0}
        self.v06 = False  # set from the firmware version at configure
        self.one_at_a_time = True  # until the firmware is known not to drop replies (0.5.x)

    # plumbing -----------------------------------------------------------------------------------
    def send(self, command: str) -> None:
        self.counts["requests"] += 1
        self.link.write(oa.frame(command))

    def query(self, command: str) -> str:
        """A request that has a reply; a missing or bad one raises ProtocolError after the
        input is resynced (whatever is left of it is dropped)."""
        return self.query_many([command])[0]

    def query_many(self, commands: list[str]) -> list[str]:
        """Several requests in one write, then their replies in order: one round trip instead
        of one per request (the device answers in order). Not on 0.6, which may discard a
        reply made while the previous one is still being sent: there, one request at a time."""
        self.counts["requests"] += len(commands)
        if not self.one_at_a_time:
            self.link.write(b"".join(oa.frame(c) for c in commands))
        out = []
        for command in commands:
            if self.one_at_a_time:
                self.link.write(oa.frame(command))
            line = self.link.readline()
            if not line.endswith(b"\n"):
                self.counts["lost_replies"] += 1
                self.resync()
                raise oa.ProtocolError(f"no reply to {command!r}")
            try:
                out.append(oa.parse_reply(line, expect_checksum=True))
            except oa.ProtocolError:
                self.counts["bad_replies"] += 1
                self.resync()
                raise
        return out

    SYNC = "r hopper_sync"  # no such property: the device answers "invalid property"

    def resync(self) -> bool:
        """Drop replies that are still on their way, so that none is taken for the answer to a
        later request: ask for a property that does not exist and read until its unmistakable
        "invalid property" answer arrives (replies come in order). False if it never does."""
        self.counts["resyncs"] = self.counts.get("resyncs", 0) + 1
        self.link.flush_input()
        self.send(self.SYNC)
        end = time.monotonic() + 2.0 * self.link.timeout  # short: the watchdog keeps running
        while time.monotonic() < end:
            line = self.link.readline()
            if line.startswith(b"invalid property"):
                return True
        return False

    def write_property(self, name: str, value: object) -> None:
        """``w``, then read it back (the device answers a successful ``w`` with nothing)."""
        self.send(f"w {name} {oa.format_value(value)}")
        back = self.query(f"r {name}")
        printed = oa.format_value(value)
        if printed[:oa.REPLY_CHARS] == back:  # as the firmware prints it, cut to 9 characters
            ok = True
        elif isinstance(value, float) and len(back) < oa.REPLY_CHARS:
            ok = math.isclose(oa.parse_float(back), value, rel_tol=1e-5, abs_tol=1e-6)
        else:
            ok = False
        if not ok:
            raise oa.ProtocolError(f"{name}: wrote {value!r}, reads back {back!r}")

    # interface ----------------------------------------------------------------------------------
    def open(self) -> None:
        self.link.open()
        self.link.flush_input()

    def close(self) -> None:
        self.link.close()

    # the firmware versions these ASCII maps are written for: 0.5.3 to 0.5.6 (read from the
    # 0.5.6 source), and 0.6.11 (from its odrive package and ODrive's 0.6 documentation)
    SUPPORTED = (((0, 5, 3), (0, 5, 6)), ((0, 6, 11), (0, 6, 11)))
    ARM_TIMEOUT = 0.2  # s: the closed-loop request is taken up on the device's next poll

    def firmware(self) -> tuple[int, int, int]:
        major, minor, rev = (oa.parse_int(r) for r in self.query_many(
            [f"r fw_version_{k}" for k in ("major", "minor", "revision")]))
        return major, minor, rev

    def configure(self, torque_limit: float, watchdog_timeout: float,
                  velocity_limit: float) -> None:
        self.v06, self.one_at_a_time = False, True
        fw = self.firmware()
        check_firmware(fw, self.SUPPORTED, "ASCII")
        self.v06 = self.one_at_a_time = fw >= (0, 6, 0)
        self.write_property("axis0.controller.config.control_mode",
                            oa.CONTROL_MODE_TORQUE_CONTROL)
        if self.v06:  # a current limit: the torque limit over the motor's torque constant
            kt = oa.parse_float(self.query("r axis0.config.motor.torque_constant"))
            if not kt > 0:
                raise oa.ProtocolError(f"axis0.config.motor.torque_constant reads {kt}: set "
                                       "the motor's torque constant on the board first")
            self.write_property("axis0.config.motor.current_soft_max",
                                float(torque_limit) / kt)
        else:
            self.write_property("axis0.motor.config.torque_lim", float(torque_limit))
        # the firmware ships 2 turn/s, limits torque near it and disarms at 1.2 times it
        self.write_property("axis0.controller.config.vel_limit", float(velocity_limit))
        self.write_property("axis0.controller.config.enable_torque_mode_vel_limit", True)
        self.write_property("axis0.controller.config.enable_overspeed_error", True)
        self.write_property("axis0.config.watchdog_timeout", float(watchdog_timeout))
        # an enabled watchdog that nothing feeds expires, in idle too: enabled only to arm
        self.write_property("axis0.config.enable_watchdog", False)

    def arm(self) -> dict:
        """Check calibration; feed the watchdog, enable it, clear the errors, request closed
        loop, then poll ``current_state`` (feeding) until the device's state machine has
        taken the request up, or ``ARM_TIMEOUT``, when the errors say why not."""
        if not self.v06:  # 0.6 says it in procedure_result once closed loop is refused
            calibrated, ready = (oa.parse_int(r) for r in self.query_many(
                ["r axis0.motor.is_calibrated", "r axis0.encoder.is_ready"]))
            if not (calibrated and ready):
                raise oa.ProtocolError(
                    "the board is not calibrated (motor.is_calibrated "
                    f"{calibrated}, encoder.is_ready {ready}): {CALIBRATE}")
        cleared = self.status().errors
        self.send("u 0")  # a fresh counter first: enabled on an empty one, it would expire
        self.write_property("axis0.config.enable_watchdog", True)
        self.send("sc")
        self.send("c 0 0")  # zero torque when the loop closes (and a feed)
        self.send(f"w axis0.requested_state {oa.AXIS_STATE_CLOSED_LOOP_CONTROL}")
        end = time.monotonic() + self.ARM_TIMEOUT
        state = -1
        while time.monotonic() < end:
            self.send("u 0")
            state = oa.parse_int(self.query("r axis0.current_state"))
            if state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
                return cleared
        errors = self.status().errors
        result = (oa.parse_int(self.query("r axis0.procedure_result")) if self.v06 else None)
        self.disarm()
        raise refused(state, errors, result, self.ARM_TIMEOUT)

    def disarm(self) -> None:
        self.send("c 0 0")
        self.send(f"w axis0.requested_state {oa.AXIS_STATE_IDLE}")
        self.send("w axis0.config.enable_watchdog 0")  # nothing feeds it from here on

    def set_torque(self, torque: float) -> None:
        self.send(oa.torque_command(0, torque))

    def read(self) -> Reading:
        m, b = (oa.parse_feedback(t) for t in self.query_many(["f 0", "f 1"]))
        return Reading(m.pos, m.vel, b.pos, b.vel)

    def status(self) -> DeviceStatus:
        names = self.ERROR_FIELDS_06 if self.v06 else self.ERROR_FIELDS
        replies = self.query_many(["r axis0.current_state", *(f"r {name}" for name in names)])
        state = oa.parse_int(replies[0])
        errors = {n: code for n, code in zip(names, map(oa.parse_int, replies[1:])) if code}
        # a reply of 9 characters may have been cut by the firmware: that code is a prefix
        cut = tuple(n for n, r in zip(names, replies[1:]) if len(r) >= oa.REPLY_CHARS)
        return DeviceStatus(state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL, errors, cut)


CALIBRATE = ("run its full calibration (requested_state 3) and save the configuration before "
             "arming")


def check_firmware(fw: tuple[int, int, int], supported: tuple, transport: str) -> None:
    """Refuse a firmware outside the ``supported`` ranges, naming them."""
    if not any(lo <= fw <= hi for lo, hi in supported):
        ranges = ", ".join(".".join(map(str, lo)) + ("" if lo == hi else
                                                     " to " + ".".join(map(str, hi)))
                           for lo, hi in supported)
        raise oa.ProtocolError(f"firmware {'.'.join(map(str, fw))} is not supported: this "
                               f"driver's {transport} protocol is written for {ranges}")


def refused(state: int, errors: dict, result: int | None, timeout: float) -> oa.ProtocolError:
    """Why the board did not enter closed loop: not calibrated (0.6's procedure_result), or
    its state and errors."""
    from hopper_hw import odrive_can as ocan

    if result == ocan.PROCEDURE_NOT_CALIBRATED:
        return oa.ProtocolError(f"the board is not calibrated (procedure_result NOT_CALIBRATED)"
                                f": {CALIBRATE}")
    why = "" if result is None else \
        f", procedure_result {ocan.PROCEDURE_RESULTS.get(result, result)}"
    return oa.ProtocolError(f"the board did not enter closed loop within {timeout} s "
                            f"(state {state}, errors {errors}{why})")


CONTROLLERS = ("odrive",)


def open_controller(kind: str, port: str, baudrate: int, reply_timeout: float,
                    can_interface: str = "", can_channel: str = "", node_id: int = 0,
                    endpoints: str = "") -> MotorController:
    """The motor controller of ``kind`` on the serial ``port``, or on CAN when
    ``can_interface`` is given (not connected yet); a bad choice raises ParameterError naming
    it and what is allowed."""
    if kind not in CONTROLLERS:
        raise ParameterError(f"motor_controller = {kind!r}: allowed: {', '.join(CONTROLLERS)}")
    if not 0.0005 <= reply_timeout <= 1.0:
        raise ParameterError(f"reply_timeout = {reply_timeout}: allowed range is "
                             "[0.0005, 1.0] s")
    if not can_interface:
        return ODriveAscii(SerialLink(port, baudrate, reply_timeout))
    from hopper_hw.motor_can import CanLink, ODriveCan, load_endpoints  # python-can: only here

    if can_interface not in CAN_INTERFACES:
        raise ParameterError(f"can_interface = {can_interface!r}: allowed: "
                             f"{', '.join(CAN_INTERFACES)} (or empty for ASCII on port)")
    if not 0 <= node_id <= 62:
        raise ParameterError(f"node_id = {node_id}: allowed range is [0, 62] (the body "
                             "encoder is node_id + 1)")
    if not can_channel:
        if can_interface != "udp_multicast":
            raise ParameterError(f"can_channel: needed for {can_interface} (e.g. can0)")
        can_channel = UDP_MULTICAST_GROUP
    if not endpoints:
        raise ParameterError("endpoints: the board's flat_endpoints.json is needed on CAN "
                             "(odrivetool gives it; ./hopper emulate --endpoints FILE writes "
                             "the emulated board's)")
    try:
        load_endpoints(endpoints)
    except ValueError as exc:
        raise ParameterError(str(exc)) from exc
    return ODriveCan(CanLink(can_interface, can_channel, node_id), endpoints)


CAN_INTERFACES = ("socketcan", "udp_multicast", "virtual")
UDP_MULTICAST_GROUP = "239.74.163.2"  # python-can's default IPv4 group
