"""An emulated ODrive (0.5.x ASCII subset) with the hopper's plant model behind it (pure: the
caller gives it request lines and the wall time; :mod:`hopper_hw.emulator` puts it on a pty).

Axis 0 drives the ball screw: its encoder reports motor turns ``p / lead``; ``c 0 <torque>``
acts on the model only in closed-loop state with torque control, limited to
``motor.config.torque_lim`` (and, as a real motor is, to the eq. 3 torque-speed envelope inside
the model). Axis 1 carries no motor: its encoder reports the body height, ``z / body_m_per_turn``
turns (both encoders count from zero at z = 0 and p = 0, as after homing).

The body hangs at the drop height, held, until axis 0 first enters closed loop; then it is let
go (every run starts with the same drop).

Firmware behaviour modelled, as ODrive fw-v0.5.6 has it (``Firmware/`` of
odriverobotics/ODrive at that tag; the lines are cited where each is modelled):

- the watchdog is checked every control tick for every axis, in every state, once
  ``config.enable_watchdog`` is set (MotorControl/main.cpp:410-420); its counter is set by a
  feed from the timeout of that moment (MotorControl/axis.cpp:166, axis.hpp:163) and the boot
  feed (axis.cpp:80) ran with the default timeout 0, so a watchdog enabled and never fed is
  expired: ``AXIS_ERROR_WATCHDOG_TIMER_EXPIRED`` latches, in idle too. ``c`` (ascii_protocol.cpp
  :207) and ``u`` (:391) feed it, as do ``p``, ``q``, ``v``, ``t`` and ``esl``
  (:meth:`Device._setpoint`), and so does entering closed loop (axis.cpp:577); ``f`` (:275),
  ``r``, ``w`` and ``sc`` do not;
- a requested state is taken up by the axis's state machine on its next 1 ms poll
  (axis.cpp:447-450 idles with ``osDelay(1)``), not when ``requested_state`` is written; it
  reads 0 once taken (axis.cpp:485), and taking it clears ``INVALID_STATE`` (:487). Closed
  loop needs a calibrated motor and an encoder direction, else ``INVALID_STATE`` and idle
  (:575, :586-597); an axis with a latched error enters and drops back to idle on the next
  tick (its checks fail: main.cpp:417-419);
- ``sc`` clears every error (ascii_protocol.cpp:336);
- the controller's velocity limit ships at 2 turn/s (controller.hpp:31): in torque control the
  torque is limited near it (controller.cpp:388-394, 137-142), and above 1.2 times it the axis
  disarms with ``CONTROLLER_ERROR_OVERSPEED`` (controller.cpp:331-339); the hopper's motor
  runs to 47 turn/s, so the driver raises the limit;
- a read's value is cut to 9 characters (:func:`_printed`); an empty line is an unknown
  command, and ``ss``, ``se`` and ``sr`` answer nothing.

With ``DeviceConfig.firmware`` 0.6.11 the same board reports as the 0.6 line does (its source
is not public; each fact's reference is where it is used): the latched errors as
``axis0.active_errors`` in ``ODriveError`` bits, the errors that ended the last closed loop as
``disarm_reason``, why a requested state ended in ``procedure_result`` (an uncalibrated board
says ``NOT_CALIBRATED`` there instead of setting ``INVALID_STATE``), the legacy per-component
fields gone, the velocity limit shipped at 10 turn/s, and the torque limited by the current
limit (``config.motor.current_soft_max``) times the torque constant. Its CANSimple side is
:mod:`hopper_hw.device_can`.

The emulator's own choices: a non-finite torque setpoint disarms with
``AXIS_ERROR_CONTROLLER_FAILED`` and ``CONTROLLER_ERROR_INVALID_INPUT_MODE`` (the firmware's
reaction to NaN is not documented); only closed loop and idle can be requested (the
calibration sequences are not emulated: ``--uncalibrated`` makes a board that refuses closed
loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hopper_hw import odrive_ascii as oa
from hopper_hw import odrive_can as ocan
from hopper_sim.model import State
from hopper_sim.params import HopperParams

REPLY_BUFFER = 10  # bytes a read's value is printed into, its terminating zero included


def _printed(value: object) -> str:
    """A property's value as ``r`` answers it: printed into a 10-byte buffer with snprintf
    (ascii_protocol.cpp:356-358, fibre-cpp/protocol.hpp:183-192), so cut to 9 characters
    without notice (100.0 reads "100.00000", a 10-digit error code loses its last digit)."""
    return oa.format_value(value)[:REPLY_BUFFER - 1]


# the setpoint commands besides c: (the control mode they set, 0 none; words needed)
SETPOINTS = {"p": (3, 3), "q": (3, 3), "v": (2, 3), "t": (3, 3), "esl": (0, 3)}

PHYSICS_DT = 0.001  # s: the longest step the model advances in (the watchdogs are checked at each)


@dataclass(eq=False)
class AxisState:
    current_state: int = oa.AXIS_STATE_IDLE
    control_mode: int = 3  # position control at power-up, as the firmware's default
    input_torque: float = 0.0
    torque_lim: float = 1.78
    watchdog_timeout: float = 0.0
    enable_watchdog: bool = False
    error: int = 0
    motor_error: int = 0
    encoder_error: int = 0
    controller_error: int = 0
    feed_deadline: float = 0.0   # s: the watchdog counter reaches zero here (boot: expired)
    requested_state: int = 0     # taken up by the next poll of the state machine
    requested_at: float = 0.0
    motor_calibrated: bool = True
    encoder_direction: int = 1   # 0: not calibrated
    # the controller's velocity limit, as fw-v0.5.6 ships it (MotorControl/controller.hpp:28-47)
    vel_limit: float = 2.0               # turn/s
    vel_limit_tolerance: float = 1.2     # overspeed above this times vel_limit
    vel_gain: float = 1.0 / 6.0          # Nm/(turn/s)
    enable_overspeed_error: bool = True
    enable_torque_mode_vel_limit: bool = True
    # 0.6 only (see FIRMWARE_06): the result of the last state requested, the errors that
    # ended the last closed loop, and the current limit [A] with the torque constant [Nm/A]
    procedure_result: int = ocan.PROCEDURE_SUCCESS
    disarm_reason: int = 0
    current_lim: float = 10.0
    torque_constant: float = 0.05
    encoder_msg_rate_ms: int = 10
    heartbeat_msg_rate_ms: int = 100

    def feed(self, now: float) -> None:
        self.feed_deadline = now + max(self.watchdog_timeout, 0.0)


@dataclass
class DeviceConfig:
    counts_per_rev: int = 8192     # both encoders
    body_m_per_turn: float = 0.2048  # m of body height per turn of axis 1 (8192 cpr: 25 um)
    drop_height: float = 0.70      # m, z at power-up (body held, then let go)
    vbus: float = 24.0             # V, reported only
    firmware: tuple[int, int, int] = (0, 5, 6)  # reported in fw_version_*
    calibrated: bool = True        # motor calibrated and encoder direction found


FIRMWARES = ((0, 5, 6), (0, 6, 11))


@dataclass
class Device:
    params: HopperParams
    config: DeviceConfig = field(default_factory=DeviceConfig)
    t0: float = 0.0

    def __post_init__(self) -> None:
        from hopper_sim.hybrid import HybridSimulator  # compiled kernel: only here

        # (the board models 0.5.6 below 0.6, 0.6.11 from it: FIRMWARES; a test may make it
        # report another version to a driver)
        cal = self.config.calibrated
        self.v06 = self.config.firmware >= (0, 6, 0)
        # 0.6.1 raised the shipped velocity limit to 10 turn/s (ODrive's changelog, 0.6.1)
        vel = 10.0 if self.v06 else 2.0
        self.axes = [AxisState(torque_lim=self.params.tau_hat, motor_calibrated=cal,
                               encoder_direction=int(cal), feed_deadline=self.t0,
                               vel_limit=vel),
                     AxisState(motor_calibrated=False, feed_deadline=self.t0, vel_limit=vel)]
        self.sim = HybridSimulator(self.params)  # the engine's entry points load here
        self.sim.reset(State(self.config.drop_height, 0.0, self.params.p_min, 0.0))
        self.t_phys = self.t0  # wall time the model has reached
        # the body is held at the drop height until the motor axis first closes its loop (the
        # operator lets go once the leg is armed), so every run starts with the same drop
        self.held = True
        # loop_stalls: turns of the emulator's loop more than its STALL apart (the host did not
        # run this process, or its own catching up took that long; a board's MCU never
        # stalls), and their total time
        self.counts = {"lines": 0, "bad_checksum": 0, "torque_commands": 0,
                       "watchdog_expired": 0, "loop_stalls": 0, "loop_stalled_ms": 0}

    # physics ------------------------------------------------------------------------------------
    def torque_output(self) -> float:
        a = self.axes[0]
        if a.current_state != oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
            return 0.0
        if a.control_mode != oa.CONTROL_MODE_TORQUE_CONTROL:
            return 0.0
        tau = a.input_torque
        if a.enable_torque_mode_vel_limit:  # controller.cpp:388-394, limitVel at :137-142
            v = self.motor_velocity()
            tau = min(max(tau, (-a.vel_limit - v) * a.vel_gain), (a.vel_limit - v) * a.vel_gain)
        lim = a.torque_lim
        if self.v06:  # the current limit, as the torque it allows
            lim = min(lim, a.current_lim * a.torque_constant)
        return max(-lim, min(lim, tau))

    def active_errors(self, a: AxisState) -> int:
        """The axis's latched errors as 0.6 reports them (``ODriveError`` bits in
        ``axis0.active_errors`` and the heartbeat): the same conditions as 0.5.6's per-component
        errors, under 0.6's names (the mapping is the emulator's reading of the two enums)."""
        code = 0
        if a.error & oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED:
            code |= ocan.ERROR_WATCHDOG_TIMER_EXPIRED
        if a.controller_error & oa.CONTROLLER_ERROR_OVERSPEED:
            code |= ocan.ERROR_VELOCITY_LIMIT_VIOLATION
        if a.controller_error & oa.CONTROLLER_ERROR_INVALID_INPUT_MODE:
            code |= ocan.ERROR_MISSING_INPUT
        if a.error & oa.AXIS_ERROR_ESTOP_REQUESTED:
            code |= ocan.ERROR_ESTOP_REQUESTED
        return code

    def clear_errors(self) -> None:
        """``sc`` (0.5.6: ascii_protocol.cpp:336), Clear_Errors on CAN. (That 0.6 clears
        ``disarm_reason`` with the errors is the emulator's choice.)"""
        for a in self.axes:
            a.error = a.motor_error = a.encoder_error = a.controller_error = 0
            a.disarm_reason = 0

    def motor_velocity(self) -> float:
        """Axis 0's velocity estimate [turn/s]."""
        return self.sim.state.pdot / self.params.lead

    def advance(self, now: float, max_steps: int = 200) -> None:
        """Bring the model and the watchdogs to wall time ``now``: in PHYSICS_DT steps and a
        last, shorter one, so that an encoder reading is of the state at ``now`` and a torque
        acts from the moment its line is handled, as on the board, whose current loop and
        encoder run at 8 kHz and more (the exact model has no step of its own)."""
        if self.held:  # the model waits; the state machine's polls go on
            a = self.axes[0]
            poll = (math.floor(a.requested_at * 1e3) + 1) * 1e-3 if a.requested_state else now
            self.t_phys = min(poll, now)
            self._control_tick(self.t_phys)
            self._poll_states(self.t_phys)
            if self.held:
                self.t_phys = now
                self._control_tick(now)
                self._poll_states(now)
                return
            # let go at the poll that closed the loop: the model runs from there
        if now - self.t_phys > max_steps * PHYSICS_DT:
            # the host stalled: do not replay seconds of physics at once
            self.t_phys = now - max_steps * PHYSICS_DT
        while now - self.t_phys > 1e-7:
            dt = min(PHYSICS_DT, now - self.t_phys)
            self.t_phys += dt
            self._control_tick(self.t_phys)
            self._poll_states(self.t_phys)
            self.sim.set_input(self.torque_output())
            self.sim.advance(dt)

    def excuse(self, stall: float) -> None:
        """The emulator itself did not run for ``stall`` seconds: move the watchdogs'
        deadlines on by that much, so that a stall of the host is not blamed on the driver."""
        for a in self.axes:
            a.feed_deadline += stall
        self.counts["loop_stalls"] += 1
        self.counts["loop_stalled_ms"] += round(stall * 1e3)

    def _control_tick(self, now: float) -> None:
        """The control tick's checks (main.cpp:410-420): an enabled watchdog whose counter ran
        out latches its error in any state, overspeed latches the controller's, and an axis with
        an error is disarmed (idle)."""
        for a in self.axes:
            if a.enable_watchdog and now > a.feed_deadline:
                if not a.error & oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED:
                    self.counts["watchdog_expired"] += 1
                a.error |= oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
            if (a is self.axes[0] and a.current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL
                    and a.enable_overspeed_error
                    and abs(self.motor_velocity()) > a.vel_limit_tolerance * a.vel_limit):
                a.controller_error |= oa.CONTROLLER_ERROR_OVERSPEED  # controller.cpp:331-339
                a.error |= oa.AXIS_ERROR_CONTROLLER_FAILED
            if a.error and a.current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
                a.current_state = oa.AXIS_STATE_IDLE
                a.procedure_result = ocan.PROCEDURE_DISARMED
                a.disarm_reason = self.active_errors(a)

    def _poll_states(self, now: float) -> None:
        """The state machine's poll (axis.cpp:454-600), once a millisecond."""
        for a in self.axes:
            if not a.requested_state or math.floor(now * 1e3) <= math.floor(a.requested_at * 1e3):
                continue
            state, a.requested_state = a.requested_state, 0
            a.error &= ~oa.AXIS_ERROR_INVALID_STATE
            if state == oa.AXIS_STATE_IDLE:
                if a.current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
                    a.procedure_result = ocan.PROCEDURE_CANCELLED
                a.current_state = oa.AXIS_STATE_IDLE
            elif (state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL and a.motor_calibrated
                    and a.encoder_direction != 0):
                a.feed(now)  # axis.cpp:577
                a.current_state = oa.AXIS_STATE_CLOSED_LOOP_CONTROL
                a.procedure_result = ocan.PROCEDURE_BUSY
                if a is self.axes[0] and not a.error:
                    self.held = False
                self._control_tick(now)  # a latched error: back to idle on this tick
            elif self.v06:  # 0.6 says why in procedure_result, not in an error bit
                a.procedure_result = (ocan.PROCEDURE_NOT_CALIBRATED
                                      if state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL
                                      else ocan.PROCEDURE_INVALID_STATE)
                a.current_state = oa.AXIS_STATE_IDLE
            else:
                a.error |= oa.AXIS_ERROR_INVALID_STATE
                a.current_state = oa.AXIS_STATE_IDLE

    # encoders -----------------------------------------------------------------------------------
    def _quantise(self, turns: float) -> float:
        cpr = self.config.counts_per_rev
        return math.floor(turns * cpr + 0.5) / cpr

    def feedback(self, axis: int, ahead: float = 0.0) -> tuple[float, float]:
        """Axis ``axis``'s encoder estimate [turn, turn/s] of the model now, its position
        carried ``ahead`` s on with its velocity (where the estimate is of a moment to come)."""
        x = self.sim.state
        if axis == 0:
            lead = self.params.lead
            return self._quantise((x.p + x.pdot * ahead) / lead), x.pdot / lead
        scale = self.config.body_m_per_turn
        return self._quantise((x.z + x.zdot * ahead) / scale), x.zdot / scale

    # protocol -----------------------------------------------------------------------------------
    def handle_line(self, raw: bytes, now: float) -> bytes | None:
        """One request line (without its end-of-line byte) at wall time ``now``: the reply
        bytes, or None where the device answers nothing."""
        self.advance(now)
        self.counts["lines"] += 1
        line = raw.split(b";", 1)[0]
        with_sum = False
        star = line.find(b"*")
        if star >= 0:
            try:
                got = int(line[star + 1:].decode("ascii").strip())
            except (UnicodeDecodeError, ValueError):
                got = -1
            if got != oa.checksum(line[:star]):
                self.counts["bad_checksum"] += 1
                return None  # the firmware drops a line whose checksum fails
            line, with_sum = line[:star], True
        try:
            text = line.decode("ascii").strip()
        except UnicodeDecodeError:
            text = "\x00"
        reply = self._execute(text, now)
        if reply is None:
            return None
        body = reply.encode("ascii")
        if with_sum:
            body += b"*%d" % oa.checksum(body)
        return body + b"\r\n"

    def _axis(self, word: str) -> AxisState | str:
        try:
            n = int(word)
        except ValueError:
            return "invalid command format"
        if not 0 <= n < len(self.axes):
            return f"invalid motor {n}"
        return self.axes[n]

    def _execute(self, text: str, now: float) -> str | None:
        if not text:  # '\r', '\n' and '!' each end a line, an empty one too
            return "unknown command"  # (ascii_protocol.cpp:417-428, the default at :125)
        words = text.split()
        cmd = words[0]
        if cmd in SETPOINTS:
            return self._setpoint(cmd, words, now)
        if cmd in ("c", "f", "u"):
            if len(words) < (3 if cmd == "c" else 2):
                return "invalid command format"
            axis = self._axis(words[1])
            if isinstance(axis, str):
                return axis
            if cmd == "f":  # does not feed the watchdog (ascii_protocol.cpp:275-289)
                pos, vel = self.feedback(int(words[1]))
                return f"{pos:f} {vel:f}"
            axis.feed(now)  # c and u feed the watchdog (ascii_protocol.cpp:219, :399)
            if cmd == "c":
                try:
                    tau = float(words[2])
                except ValueError:
                    return "invalid command format"
                self.counts["torque_commands"] += 1
                axis.control_mode = oa.CONTROL_MODE_TORQUE_CONTROL
                if not math.isfinite(tau):
                    axis.input_torque = 0.0
                    axis.error |= oa.AXIS_ERROR_CONTROLLER_FAILED
                    axis.controller_error |= oa.CONTROLLER_ERROR_INVALID_INPUT_MODE
                    axis.current_state = oa.AXIS_STATE_IDLE
                else:
                    axis.input_torque = tau
            return None
        if cmd == "sc":
            self.clear_errors()
            return None
        if cmd in ("ss", "se", "sr"):  # save, erase, reboot: silent (ascii_protocol.cpp:330-339)
            return None  # (their effects on the configuration are not emulated)
        if cmd in ("r", "w"):
            if len(words) < 2 or (cmd == "w" and len(words) < 3):
                return "invalid command format"
            return self._property(words[1], words[2] if cmd == "w" else None, now)
        return "unknown command"

    def _setpoint(self, cmd: str, words: list[str], now: float) -> str | None:
        """``p``, ``q``, ``v``, ``t`` and ``esl``: each sets its control mode (and ``q`` its
        limits) and feeds the watchdog (ascii_protocol.cpp: p :133-151, q :159-177,
        v :185-199, t :253-267, esl :227-242, which answers "encoder set to N"). Only torque
        control moves the emulated motor: a position or velocity setpoint leaves it without
        torque (the position and velocity loops are not emulated), and ``esl`` does not move
        the encoder's count."""
        mode, least = SETPOINTS[cmd]
        if len(words) < least:
            return "invalid command format"
        axis = self._axis(words[1])
        if isinstance(axis, str):
            return axis
        try:
            values = [float(w) for w in words[2:]] if cmd != "esl" else [int(words[2], 0)]
        except ValueError:
            return "invalid command format"
        if mode:
            axis.control_mode = mode
        if cmd == "q" and len(values) >= 2:
            axis.vel_limit = values[1]
        if cmd == "q" and len(values) >= 3:
            axis.torque_lim = values[2]
        axis.feed(now)
        return f"encoder set to {values[0]}" if cmd == "esl" else None

    _FIELDS = {"current_state": ("current_state", int, False),
               "requested_state": ("requested_state", int, True),
               "motor.is_calibrated": ("motor_calibrated", bool, False),
               "encoder.is_ready": ("motor_calibrated", bool, False),
               "encoder.config.direction": ("encoder_direction", int, False),
               "error": ("error", int, True),
               "motor.error": ("motor_error", int, True),
               "encoder.error": ("encoder_error", int, True),
               "controller.error": ("controller_error", int, True),
               "controller.config.control_mode": ("control_mode", int, True),
               "controller.input_torque": ("input_torque", float, True),
               "motor.config.torque_lim": ("torque_lim", float, True),
               "config.watchdog_timeout": ("watchdog_timeout", float, True),
               "config.enable_watchdog": ("enable_watchdog", bool, True),
               "controller.config.vel_limit": ("vel_limit", float, True),
               "controller.config.vel_limit_tolerance": ("vel_limit_tolerance", float, True),
               "controller.config.vel_gain": ("vel_gain", float, True),
               "controller.config.enable_overspeed_error": ("enable_overspeed_error", bool,
                                                            True),
               "controller.config.enable_torque_mode_vel_limit": (
                   "enable_torque_mode_vel_limit", bool, True)}

    # 0.6 moved the errors to axis0.active_errors, disarm_reason and procedure_result (the
    # per-component error field is "0.6.0 legacy": odrive 0.6.11 utils.py:146-149) and the
    # calibration flags out of the motor and encoder objects. The current limit and torque
    # constant are under config.motor as ODrive's 0.6 documentation names them (not checked
    # against a 0.6 board here)
    _LEGACY = frozenset({"error", "motor.error", "encoder.error", "controller.error",
                         "motor.is_calibrated", "encoder.is_ready", "encoder.config.direction",
                         "motor.config.torque_lim"})
    _FIELDS_06 = {"active_errors": ("active_errors", int, False),
                  "disarm_reason": ("disarm_reason", int, False),
                  "procedure_result": ("procedure_result", int, False),
                  "config.motor.current_soft_max": ("current_lim", float, True),
                  "config.motor.torque_constant": ("torque_constant", float, True),
                  "config.can.encoder_msg_rate_ms": ("encoder_msg_rate_ms", int, True),
                  "config.can.heartbeat_msg_rate_ms": ("heartbeat_msg_rate_ms", int, True)}

    def field(self, rest: str) -> tuple[str, type, bool] | None:
        """(attribute, type, writable) of the axis property ``rest`` on this firmware."""
        if self.v06:
            if rest in self._LEGACY:
                return None
            return self._FIELDS_06.get(rest) or self._FIELDS.get(rest)
        return self._FIELDS.get(rest)

    def get(self, a: AxisState, attr: str) -> object:
        return self.active_errors(a) if attr == "active_errors" else getattr(a, attr)

    def _property(self, name: str, value: str | None, now: float) -> str | None:
        if name == "vbus_voltage":
            return _printed(self.config.vbus) if value is None else "not implemented"
        if name in ("fw_version_major", "fw_version_minor", "fw_version_revision"):
            v = self.config.firmware[("fw_version_major", "fw_version_minor",
                                      "fw_version_revision").index(name)]
            return _printed(v) if value is None else "not implemented"
        head, _, rest = name.partition(".")
        if head not in ("axis0", "axis1"):
            return "invalid property"
        a = self.axes[int(head[-1])]
        if rest in ("encoder.pos_estimate", "encoder.vel_estimate"):
            if value is not None:
                return "not implemented"
            pos, vel = self.feedback(int(head[-1]))
            return _printed(pos if rest.endswith("pos_estimate") else vel)
        spec = self.field(rest)
        if spec is None:
            return "invalid property"
        attr, kind, writable = spec
        if value is None:
            return _printed(kind(self.get(a, attr)))
        if not writable:
            return "not implemented"
        try:
            if kind is bool:
                if value not in ("0", "1", "true", "false", "True", "False"):
                    raise ValueError(value)
                parsed: object = value in ("1", "true", "True")
            else:
                parsed = kind(float(value)) if kind is int else kind(value)
        except ValueError:
            return "not implemented"
        if rest == "requested_state":
            self._request_state(a, int(parsed), now)
        else:
            setattr(a, attr, parsed)
        return None

    def _request_state(self, a: AxisState, state: int, now: float) -> None:
        """Written now, taken up by the state machine's next poll (:meth:`_poll_states`)."""
        a.requested_state, a.requested_at = state, now
