"""The hardware driver's logic (pure; no ROS): connection with backoff, arming, e-stop, the
command path through :class:`~hopper_hw.safety.TorqueGuard`, the host command timeout, and the
device's state and errors. The node (:mod:`hopper_hw.driver_node`) only moves messages.

Safety rules: the driver starts disarmed; a lost or failing port disarms it (the device's
watchdog idles the motor on its own) and it reconnects with exponential backoff, staying
disarmed until armed again; an e-stop latches until the next arm; while armed, no fresh command
for ``command_timeout`` sends zero torque (which also keeps the device's watchdog fed, so the
motor is only left alone when the driver itself stops)."""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

from hopper_hw import odrive_ascii as oa
from hopper_hw.motor import LinkError, MotorController
from hopper_hw.safety import TorqueGuard
from hopper_sim.params import HopperParams

T = TypeVar("T")


@dataclass(frozen=True)
class DriverConfig:
    """Driver settings (SI units); defaults are assumptions for a rebuild, not from the paper."""

    control_rate: float = 1000.0     # Hz, sensor samples per second
    command_timeout: float = 0.02    # s, host side: no fresh command -> zero torque
    watchdog_timeout: float = 0.1    # s, the device's own watchdog
    torque_limit: float = 1.78       # Nm, at most the stall torque
    p_low: float = -0.002            # m, soft stroke limits of the actuator (the nut's end stop
    p_high: float = 0.08             #    is at p_min = 0; the screw's travel ends beyond p_high)
    body_m_per_turn: float = 0.2048  # m of body height per turn of axis 1
    z_offset: float = 0.0            # m, z at zero turns of axis 1 (homing)
    p_offset: float = 0.0            # m, p at zero turns of axis 0 (homing)
    status_period: float = 0.1       # s, how often the device's state and errors are read
    arm_on_start: bool = False       # arm once the first valid command arrives
    # arm_on_start only once a recorder reads the chain, and the node's writers of the samples
    # and of the torque writes (/hopper/applied_torque) have a reader
    wait_for_recorder: bool = False
    backoff_max: float = 2.0         # s, longest wait between reconnection attempts

    RANGES = {"control_rate": (10.0, 2000.0), "command_timeout": (0.001, 1.0),
              "watchdog_timeout": (0.01, 10.0), "torque_limit": (1e-3, 1.78),
              "p_low": (-1.0, 1.0), "p_high": (-1.0, 1.0), "body_m_per_turn": (1e-6, 100.0),
              "z_offset": (-10.0, 10.0), "p_offset": (-1.0, 1.0),
              "status_period": (0.01, 10.0), "backoff_max": (0.1, 60.0)}

    def __post_init__(self) -> None:
        for name, (lo, hi) in self.RANGES.items():
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise ValueError(f"{name} = {v}: allowed range is [{lo}, {hi}]")
        if self.p_low >= self.p_high:
            raise ValueError(f"p_low = {self.p_low} must be below p_high = {self.p_high}")


@dataclass(frozen=True)
class Sample:
    z: float          # m, body height
    p: float          # m, actuator length
    omega: float      # rad/s, motor speed
    zdot: float       # m/s, from the encoder's velocity estimate
    pdot: float       # m/s
    applied: float    # Nm, torque last sent to the motor
    commanded: float  # Nm, torque last commanded by the controller


@dataclass
class LegDriver:
    device: MotorController
    params: HopperParams
    config: DriverConfig
    counts: dict = field(default_factory=lambda: {
        "samples": 0, "reads_failed": 0, "zero_after_failed_read": 0, "link_lost": 0,
        "connects": 0, "timeouts": 0, "stale_stamp": 0, "device_disarmed": 0,
        "foreign_publishers": 0, "refused_publishers": 0, "torques_written": 0,
        "torques_unechoed": 0})
    wall_ns: Callable[[], int] = time.time_ns  # the clock the sample stamps are on

    def __post_init__(self) -> None:
        c = self.config
        if c.torque_limit > self.params.tau_hat:
            raise ValueError(f"torque_limit = {c.torque_limit}: allowed range is "
                             f"[0.001, {self.params.tau_hat}] (the stall torque)")
        self.guard = TorqueGuard(self.params, c.torque_limit, c.p_low, c.p_high)
        self.connected = self.armed = self.estopped = self.armed_once = False
        self.backoff, self.next_attempt = 0.1, 0.0
        self.device_errors: dict = {}
        self.last_error = ""
        self.p = self.omega = 0.0
        self.applied = self.commanded = 0.0
        self.last_cmd = -math.inf  # monotonic time of the last command sent
        self.zero_sent = True
        self.next_status = 0.0
        self.next_arm_try = 0.0
        self.first_armed: float | None = None  # monotonic time of the first arming
        # with wait_for_recorder, arm_on_start waits until a recorder says it reads every
        # stream of the chain (recorder_ready): a recorded run's bag then starts before the
        # leg hops, with the controller's commands in it from the first
        self.recorder_ready = not c.wait_for_recorder
        self.told_waiting = False
        self.notices: list[tuple[str, str]] = []  # (level, text) for the node's logger
        # (wall ns, Nm) of each torque written, in order, once its time is known; and those
        # whose echo is awaited: (wall ns before the write, after it, Nm, the echo's bytes)
        self.sent: list[tuple[int, float]] = []
        self.unechoed: deque[tuple[int, int, float, bytes | None]] = deque()
        self.read_ns = 0  # wall ns of the last sample's encoder reading
        # whether the command topic's publishers are exactly the configured controller, and
        # whether another node publishes it (the node tells, from the ROS graph: writers());
        # until it has looked, nothing is known: no arming
        self.sole_writer = self.foreign_writer = self.pending_writer = False
        self.writers_text = "the command topic's publishers not seen yet"

    VELOCITY_MARGIN = 1.25  # the device's velocity limit over the motor's no-load speed

    def velocity_limit(self) -> float:
        """The device's velocity limit [turn/s]: the motor's no-load speed (eq. 3) with a
        margin, so that only a runaway (above 1.2 times it) trips its overspeed error."""
        return self.VELOCITY_MARGIN * self.params.omega_hat / (2.0 * math.pi)

    def _notice(self, level: str, text: str) -> None:
        self.notices.append((level, text))

    def _send(self, tau: float) -> None:
        """Write a torque to the device and note when it was written (for the node to
        publish: a replay of the run switches the torque there)."""
        before = self.wall_ns()
        echo = self.device.set_torque(tau)
        self._written(tau, before, echo)

    def _written(self, tau: float, before: int | None = None, echo: bytes | None = None) -> None:
        """Note a torque the device now acts on, and how many in all. Its time is the echo's
        where the transport gives one (:meth:`settle_writes`, called by the node before it
        publishes the writes), else the host's after the write."""
        after = self.wall_ns()
        self.counts["torques_written"] += 1
        if echo is None and not self.unechoed:
            self.sent.append((after, tau))
            return
        self.unechoed.append((after if before is None else before, after, tau, echo))

    ECHO_WAIT_NS = 20_000_000  # a torque's echo is awaited this long, then the host's time

    def settle_writes(self) -> None:
        """Time the torques written whose echoes have come, each at its echo's: the moment
        the command went out, when the board took it (the host's clock after the write runs
        late by the sending thread's turn, 30-300 us measured over udp_multicast). One
        whose echo has not come within ECHO_WAIT_NS, or that has none, keeps the host's
        time; the times are released in the order of the writes."""
        if not self.unechoed:
            return
        for echo, ns in self.device.torque_echoes():
            i = next((k for k, (before, _, _, want) in enumerate(self.unechoed)
                      if want == echo and ns >= before), None)
            if i is None:
                continue  # not a write awaited (the device's own zero while arming, ...)
            for _ in range(i):  # written before it and not echoed: lost on the way back
                self._host_time()
            _, _, tau, _ = self.unechoed.popleft()
            self.sent.append((ns, tau))
        late = self.wall_ns() - self.ECHO_WAIT_NS
        while self.unechoed and (self.unechoed[0][3] is None or self.unechoed[0][1] < late):
            self._host_time()

    def _host_time(self) -> None:
        _, after, tau, echo = self.unechoed.popleft()
        self.sent.append((after, tau))
        if echo is not None:
            self.counts["torques_unechoed"] += 1

    # connection ---------------------------------------------------------------------------------
    def connect(self, now: float) -> bool:
        """Open, configure and read the device, at most once per backoff interval."""
        if self.connected or now < self.next_attempt:
            return self.connected
        try:
            self.device.open()
            self.device.configure(self.config.torque_limit, self.config.watchdog_timeout,
                                  self.velocity_limit())
            st = self.device.status()
            if st.armed:  # left armed by a previous driver: make it safe first
                self.device.disarm()
        except (LinkError, oa.ProtocolError) as exc:
            self.device.close()
            self.last_error = str(exc)
            self.next_attempt = now + self.backoff
            self._notice("warning", f"{exc}; retry in {self.backoff:.1f} s")
            self.backoff = min(2.0 * self.backoff, self.config.backoff_max)
            return False
        self.connected, self.armed, self.backoff = True, False, 0.1
        self.device_errors = st.errors
        self.counts["connects"] += 1
        self._notice("info", f"connected (disarmed); device errors: {describe(st.errors)}")
        return True

    def _lose_link(self, exc: Exception, now: float) -> None:
        self.counts["link_lost"] += 1
        self.last_error = str(exc)
        self._notice("error", f"{exc}: disarmed (the device's watchdog idles the motor); "
                              "reconnecting")
        self.device.close()
        self.connected = self.armed = False
        self.applied = 0.0
        self.next_attempt = now + self.backoff

    # the loop -----------------------------------------------------------------------------------
    def tick(self, now: float) -> Sample | None:
        """One control period at monotonic time ``now`` [s]: the new sample, or None."""
        if not self.connect(now):
            return None
        c = self.config
        before = self.wall_ns()
        ok, r = self._exchange(self.device.read, now)
        # the device read its encoders while it answered: the middle of the exchange is the
        # best guess of when (the stamp before the request was up to a reply time early)
        self.read_ns = (before + self.wall_ns()) // 2
        if ok and r is None:  # nothing new since the last sample (a board that sends its
            return None       # estimates by itself, asked between two): no sample, no harm
        if ok and r is not None and r.stamp_ns:  # the transport's own time of the reading
            self.read_ns = r.stamp_ns
        if not ok or r is None:
            if self.connected and self.armed:
                # no reading, so no command can answer one: zero torque now, which also feeds
                # the device's watchdog through a burst of lost replies (a dead driver still
                # trips it)
                self._exchange(lambda: self._send(0.0), now)
                self.applied = 0.0
                self.counts["zero_after_failed_read"] += 1
            return None
        lead = self.params.lead
        self.p = c.p_offset + r.motor_turns * lead
        self.omega = 2.0 * math.pi * r.motor_vel
        sample = Sample(c.z_offset + r.body_turns * c.body_m_per_turn, self.p, self.omega,
                        r.body_vel * c.body_m_per_turn, r.motor_vel * lead, self.applied,
                        self.commanded)
        self.counts["samples"] += 1
        self._exchange(lambda: self._housekeeping(now), now)
        return sample

    def _housekeeping(self, now: float) -> None:
        """Zero torque once commands are stale; the device's state and errors now and then."""
        if self.armed and now - self.last_cmd > self.config.command_timeout:
            if not self.zero_sent:
                self.counts["timeouts"] += 1
                self._notice("warning", "no fresh torque command: zero torque")
            self._send(0.0)  # also feeds the device's watchdog
            self.applied, self.zero_sent = 0.0, True
        if now >= self.next_status:
            self.next_status = now + self.config.status_period
            self._check_device()

    def _exchange(self, fn: Callable[[], T], now: float) -> tuple[bool, T | None]:
        """One exchange with the device: a protocol error is counted and skips this sample or
        command; a link error loses the link. (True, result) or (False, None)."""
        try:
            return True, fn()
        except oa.ProtocolError as exc:
            self.counts["reads_failed"] += 1
            self.last_error = str(exc)
        except LinkError as exc:
            self._lose_link(exc, now)
        return False, None

    def _check_device(self) -> None:
        st = self.device.status()
        if st.errors and st.errors != self.device_errors:
            self._notice("error", f"device errors: {describe(st.errors)}")
            if st.truncated:
                self._notice("warning", f"{', '.join(st.truncated)}: the firmware prints at "
                             "most 9 characters, so the code above may be cut short (read it "
                             "in full with odrivetool)")
        self.device_errors = st.errors
        if self.armed and not st.armed:
            self.counts["device_disarmed"] += 1
            self.armed, self.applied = False, 0.0
            self._notice("error", f"the device left closed loop ({describe(st.errors)}): "
                                  "disarmed")

    def command(self, torque: float, age: float, now: float) -> bool:
        """A torque command [Nm] whose stamp is ``age`` s old; True if it reached the motor."""
        if self.foreign_writer or self.pending_writer:  # it may be the other node's: refused
            self.counts["refused_publishers"] += 1
            return False
        if not self.guard.check(torque):
            return False  # counted by the guard; never sent
        if age < -0.001 or age > self.config.command_timeout:
            self.counts["stale_stamp"] += 1
            return False
        if not self.connected:
            return False
        if self.config.arm_on_start and not self.armed_once and not self.estopped:
            if not self.recorder_ready:
                if not self.told_waiting:
                    self.told_waiting = True
                    self._notice("info", "arm_on_start: waiting for the recorder to read the "
                                         "sensor, state and command streams")
            elif now >= self.next_arm_try:
                self.next_arm_try = now + 1.0
                try:
                    self.arm("arm_on_start", now)
                except (oa.ProtocolError, LinkError) as exc:
                    self._notice("error", f"arm_on_start: not armed: {exc}")
        if not self.armed:
            return False
        tau = self.guard.limit(torque, self.p, self.omega)
        if not self._exchange(lambda: self._send(tau), now)[0]:
            return False
        self.applied, self.commanded = tau, torque
        self.last_cmd, self.zero_sent = now, False
        return True

    # who commands -------------------------------------------------------------------------------
    def writers(self, sole: bool, foreign: bool, why: str, pending: bool = False) -> None:
        """What the ROS graph says of the command topic's publishers: ``sole``, exactly the
        configured controller; ``foreign``, another node publishes it too; ``pending``, a
        publisher whose node is not known yet. Armed only while sole; disarmed at once when a
        foreign publisher appears; while a foreign or pending one is there, every command is
        refused (it may be that node's); not armed again until asked."""
        if foreign and not self.foreign_writer:
            self.counts["foreign_publishers"] += 1
            text = f"{why}: only the configured controller may command the motor"
            if self.armed:
                self.disarm()
                self._notice("error", f"{text}; disarmed (arm again once it is gone)")
            else:
                self._notice("error", text)
        elif sole and not self.sole_writer:
            self._notice("info", why)
        self.sole_writer, self.foreign_writer, self.writers_text = sole, foreign, why
        self.pending_writer = pending

    # arming -------------------------------------------------------------------------------------
    def arm(self, why: str, now: float) -> str:
        """Clear the device's errors and close its loop; raises ProtocolError or LinkError."""
        if not self.connected:
            raise oa.ProtocolError(f"not connected: {self.last_error or 'no device'}")
        if not self.sole_writer:
            raise oa.ProtocolError(f"not armed while {self.writers_text}")
        cleared = self.device.arm()
        if not self.armed_once:
            self.first_armed = now
        self.armed, self.estopped, self.armed_once = True, False, True
        self.device_errors = {}
        self.last_cmd = now
        text = f"armed ({why}); errors cleared: {describe(cleared)}"
        self._notice("info", text)
        return text

    def disarm(self) -> None:
        was = self.armed
        self.armed, self.applied = False, 0.0
        if self.connected:
            try:
                self.device.disarm()
                if was:
                    self._written(0.0)  # idle: no torque from here
            except (LinkError, oa.ProtocolError) as exc:
                self._notice("error", f"disarm: {exc}")

    def estop(self) -> None:
        self.estopped = True
        self.disarm()
        self._notice("error", "E-STOP: disarmed until armed again")

    # reporting ----------------------------------------------------------------------------------
    def state_name(self) -> str:
        if not self.connected:
            return "disconnected"
        if self.estopped:
            return "estop"
        return "armed" if self.armed else "disarmed"

    def report(self, now: float) -> dict[str, str]:
        """The driver's state and counts for /diagnostics; ``armed_for`` is the time [s] since
        the first arming at ``now`` (empty before it)."""
        link = getattr(self.device, "counts", {})
        since = "" if self.first_armed is None else f"{now - self.first_armed:.3f}"
        return {"state": self.state_name(), "armed_for": since,
                "device_errors": describe(self.device_errors),
                "last_error": self.last_error,
                **{k: str(v) for k, v in {**self.counts, **self.guard.counts, **link}.items()},
                # written, not yet published: their echo awaited (hopper_bag.audit)
                "torques_awaiting_echo": str(len(self.unechoed))}


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # rmw's name for a writer whose node is not known yet


def command_writers(writers: list[tuple[str, str]], controller: str,
                    topic: str) -> tuple[bool, bool, str, bool]:
    """What the command topic's publishers, ``(namespace, node name)`` each as the ROS graph
    lists them, say to :meth:`LegDriver.writers`: (sole, foreign, why, pending). A writer
    discovered before its node's name has arrived is named ``UNKNOWN_NODE`` for a moment (seen
    as the controller started): neither the controller nor another node yet, and while one is
    there no command is taken."""
    pending = any(name == UNKNOWN_NODE for _, name in writers)
    names = sorted(f"{ns.rstrip('/')}/{name}" for ns, name in writers if name != UNKNOWN_NODE)
    mine = [n for n in names if n == controller]
    foreign = [n for n in names if n != controller]
    if pending and not foreign:
        why = f"a publisher of {topic} not identified yet"
    elif foreign:
        why = f"{', '.join(foreign)} publishes {topic}"
    elif not mine:
        why = f"no publisher of {topic} (the controller {controller})"
    elif len(mine) > 1:
        why = f"{len(mine)} publishers named {controller} on {topic}"
    else:
        why = f"{controller} is the only publisher of {topic}"
    return (not pending and len(names) == 1 and len(mine) == 1, bool(foreign) or len(mine) > 1,
            why, pending)


def describe(errors: dict) -> str:
    """Each error field with its code and, where the names are known, their names (0.5.x's
    axis error bits, 0.6's ODriveError bits)."""
    from hopper_hw import odrive_can as ocan

    def names(k: str, v: int) -> str:
        if k.endswith((".active_errors", ".disarm_reason")):
            return f" ({ocan.describe_errors(v)})"
        if k.endswith(".error") and k.count(".") == 1:
            return f" ({oa.describe_axis_error(v)})"
        return ""
    if not errors:
        return "none"
    return ", ".join(f"{k} = 0x{v:x}{names(k, v)}" for k, v in errors.items())
