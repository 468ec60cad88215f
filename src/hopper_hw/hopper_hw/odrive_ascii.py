"""The ODrive 0.5.x ASCII protocol, the subset the hopper uses (pure; no I/O).

Framing, as the firmware does it (``Firmware/communication/ascii_protocol.cpp``, 0.5.x):
- a request is one line ended by ``\\n`` (the device also ends lines at ``\\r`` and ``!``);
  ``;`` starts a comment; an optional ``*<n>`` gives the decimal XOR of every byte before the
  ``*``. A request whose checksum is wrong is dropped without a reply;
- a reply is text, then ``*<n>`` (the XOR of the text) when the request carried a checksum,
  then ``\\r\\n``. There is no echo. Commands that succeed silently (``c``, ``w``, ``u``, ``sc``)
  send nothing back;
- error replies are text: ``invalid command format``, ``invalid motor <n>``,
  ``invalid property``, ``not implemented``, ``unknown command``.

The commands: ``c <axis> <torque Nm>`` (torque setpoint, feeds the watchdog), ``f <axis>``
(reply ``<pos turns> <vel turns/s>`` printed with ``%f``), ``r <property>``,
``w <property> <value>``, ``u <axis>`` (feed the watchdog), ``sc`` (clear errors).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# axis states (ODrive enums, 0.5.x)
AXIS_STATE_IDLE = 1
AXIS_STATE_CLOSED_LOOP_CONTROL = 8
# controller.config.control_mode
CONTROL_MODE_TORQUE_CONTROL = 1
# axis.error bits (0.5.x)
AXIS_ERROR_INVALID_STATE = 0x1
AXIS_ERROR_CONTROLLER_FAILED = 0x200
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED = 0x800
AXIS_ERROR_ESTOP_REQUESTED = 0x4000
AXIS_ERRORS = {AXIS_ERROR_INVALID_STATE: "INVALID_STATE",
               AXIS_ERROR_CONTROLLER_FAILED: "CONTROLLER_FAILED",
               AXIS_ERROR_WATCHDOG_TIMER_EXPIRED: "WATCHDOG_TIMER_EXPIRED",
               AXIS_ERROR_ESTOP_REQUESTED: "ESTOP_REQUESTED"}
# axis.controller.error bits
CONTROLLER_ERROR_OVERSPEED = 0x1
CONTROLLER_ERROR_INVALID_INPUT_MODE = 0x2

ERROR_REPLIES = ("invalid command format", "invalid motor", "invalid property",
                 "not implemented", "unknown command")


class ProtocolError(Exception):
    """A reply that is missing, garbled, fails its checksum, or is an error text."""


def checksum(data: bytes) -> int:
    """XOR of the bytes: the protocol's (GCode-style) checksum."""
    c = 0
    for b in data:
        c ^= b
    return c


def frame(command: str, with_checksum: bool = True) -> bytes:
    """One request line: ``command``, optionally `` *<checksum>``, then ``\\n``."""
    if any(ch in command for ch in "\r\n!;*"):
        raise ValueError(f"command {command!r} holds a framing character")
    body = command.encode("ascii")
    if with_checksum:
        body += b" "
        body += b"*%d" % checksum(body)
    return body + b"\n"


def torque_command(axis: int, torque: float) -> str:
    """``c <axis> <torque>``; refuses a non-finite torque (the caller gates it first)."""
    if not math.isfinite(torque):
        raise ValueError(f"torque {torque!r} is not finite")
    return f"c {axis} {torque:.6f}"


def parse_reply(line: bytes, expect_checksum: bool) -> str:
    """The text of one reply line (``\\r\\n`` or ``\\n`` ended); raises ProtocolError if the
    line is empty, not ASCII, misses its checksum or fails it, or is an error reply."""
    text = line.rstrip(b"\r\n")
    if expect_checksum:
        star = text.rfind(b"*")
        if star < 0:
            raise ProtocolError(f"reply {line!r} has no checksum")
        try:
            got = int(text[star + 1:].decode("ascii"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise ProtocolError(f"reply {line!r}: unreadable checksum") from exc
        text = text[:star]
        if got != checksum(text):
            raise ProtocolError(f"reply {line!r}: checksum {got} != {checksum(text)}")
    try:
        s = text.decode("ascii")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"reply {line!r} is not ASCII") from exc
    if any(s.startswith(e) for e in ERROR_REPLIES):
        raise ProtocolError(f"device error: {s}")
    return s


@dataclass(frozen=True)
class Feedback:
    pos: float  # turns
    vel: float  # turns/s


def parse_feedback(text: str) -> Feedback:
    """The reply to ``f <axis>``: two floats."""
    parts = text.split()
    if len(parts) != 2:
        raise ProtocolError(f"feedback {text!r}: expected '<pos> <vel>'")
    try:
        pos, vel = float(parts[0]), float(parts[1])
    except ValueError as exc:
        raise ProtocolError(f"feedback {text!r}: not numbers") from exc
    if not (math.isfinite(pos) and math.isfinite(vel)):
        raise ProtocolError(f"feedback {text!r}: not finite")
    return Feedback(pos, vel)


def parse_int(text: str) -> int:
    try:
        return int(text)
    except ValueError as exc:
        raise ProtocolError(f"expected an integer, got {text!r}") from exc


def parse_float(text: str) -> float:
    try:
        return float(text)
    except ValueError as exc:
        raise ProtocolError(f"expected a number, got {text!r}") from exc


REPLY_CHARS = 9  # a read's value is printed into 10 bytes: 9 characters and the zero (fw 0.5.6)


def format_value(value: object) -> str:
    """How the device prints a property: booleans as 0/1, integers in decimal, floats with
    ``%f``."""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    assert isinstance(value, float), value
    return f"{value:f}"


def describe_axis_error(code: int) -> str:
    names = [n for bit, n in AXIS_ERRORS.items() if code & bit]
    rest = code & ~sum(AXIS_ERRORS)
    if rest:
        names.append(f"0x{rest:x}")
    return "|".join(names) if names else "none"
