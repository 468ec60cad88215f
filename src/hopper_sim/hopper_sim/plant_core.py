"""The simulated plant's timing policy (pure; no ROS): lockstep, degraded, realtime catch-up,
the recorder's hold, pause and run_until, with an injected clock.

The plant node translates: a command's stamp and torque in (:meth:`PlantCore.on_command`), its
timers (:meth:`PlantCore.lockstep_tick`, :meth:`PlantCore.realtime_tick`), the recorder's
progress, reset and pause; and out, through a :class:`PlantPort`, the samples, the counts of
who is matched on the streams, whether a peer is gone, the log and the diagnostics.

Lockstep: the plant publishes its sample and waits for the command whose stamp is that
sample's, for as long as the controller and the estimator live (a peer is gone only when the
ROS graph says so, :mod:`hopper_sim.peers`); nothing is decided by wall time while they live.
A peer gone: zero torque at ``degraded_pace`` simulated seconds per wall second, until a
command answers a recent sample again. A reader or command writer that matched after a sample
went out may have missed it, and a message of the chain may have been lost before its reader
matched (a node that started late): the same bytes go out again, at once for a new match and
every ``SEND_AGAIN_AFTER`` without an answer. A repeat changes nothing but a counter: the
estimator and the controller answer a sample they answered with the same bytes, the plant
counts a second answer stale, and the recorder keeps one copy. Realtime: the simulated time follows
the clock; a late tick takes the steps it missed (counted), and a command older than
``command_timeout`` is stale (zero torque).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from hopper_sim.command_gate import CommandGate
from hopper_sim.hybrid import HybridSimulator
from hopper_sim.model import ModelError, State
from hopper_sim.params import HopperParams, ParameterError
from hopper_sim.peers import Peer
from hopper_sim.recorder_pace import RecorderPace
from hopper_sim.sensors import SensorModel, SensorSampler

TIMING_MODES = ("lockstep", "realtime")
LOOK_AFTER = 0.01  # s of wall time waiting for a command before the plant looks at its peers
SEND_AGAIN_AFTER = 0.5  # s of wall time without an answer: the sample goes out again
MAX_CATCH_UP = 20  # steps one timer call may take (realtime behind, degraded pace)
RECORDER_REPORT = 20  # samples between a recorder's progress reports
BACK_WITHIN = 0.05  # s: a degraded plant takes a command this recent as its controller's return
PACE_SLACK = 0.1  # s of wall time: a paced plant further behind its schedule starts it again


def _param(default: object, doc: str, lo: float | None = None, hi: float | None = None):
    """A PlantConfig field with the node parameter's description and range."""
    return field(default=default, metadata={"doc": doc, "range": (lo, hi)})


@dataclass(frozen=True)
class PlantConfig:
    """The plant node's own parameters (the robot's are :class:`HopperParams`)."""

    control_rate: float = _param(1000.0, "sensor rate [Hz]", 10.0, 10000.0)
    timing_mode: str = _param("lockstep", "lockstep | realtime")
    drop_height: float = _param(0.70, "drop from rest at z [m] (>= l0)", 0.0, 5.0)
    command_timeout: float = _param(0.02, "realtime: a command older than this is stale [s]",
                                    0.0, 10.0)
    degraded_pace: float = _param(1.0, "lockstep without commands: zero-torque sim seconds "
                                  "per wall second", 0.01, 10.0)
    wait_for_subscribers: int = _param(1, "lockstep starts once this many nodes read "
                                       "/hopper/sensors (2 with a recorder)")
    wait_for_recorder: bool = _param(False, "lockstep starts once the recorder says it reads "
                                     "every stream of the chain (set with a recorder)")
    run_until: float = _param(0.0, "stop stepping at this sim time and report it on "
                              "/diagnostics [s] (0: run on)", 0.0, 1e9)
    record_max_lag: float = _param(0.25, "lockstep: hold while the recorder is this far "
                                   "behind [sim s]", 0.01, 10.0)
    lockstep_pace: float = _param(0.0, "lockstep: at most this many simulated seconds per "
                                  "wall second (0: as fast as the chain answers; 1: real "
                                  "time, to watch it live)", 0.0, 1000.0)
    sensor_noise: bool = _param(True, "encoder quantisation and pot noise")
    seed: int = _param(1, "sensor noise seed")

    def check(self, params: HopperParams) -> PlantConfig:
        if self.timing_mode not in TIMING_MODES:
            raise ParameterError(f"timing_mode = {self.timing_mode!r}: allowed: "
                                 f"{', '.join(TIMING_MODES)}")
        if self.drop_height < params.l0:
            raise ParameterError(f"drop_height = {self.drop_height}: allowed range is "
                                 f"[l0 = {params.l0}, 5.0] m")
        return self


class PlantPort(Protocol):
    """What the plant core asks of its node."""

    def send_sample(self, ns: int, values: tuple[float, ...]) -> tuple[int, int]:
        """Publish the sample stamped ``ns`` (sensor values, applied torque, command);
        returns the (sample readers, command writers) matched as it went out."""

    def send_again(self) -> None:
        """Publish the last sample's bytes again."""

    def matched(self) -> tuple[int, int]:
        """(sample readers, command writers) matched now."""

    def gone(self, peer: Peer) -> bool:
        """Whether ``peer`` left the graph or its liveliness lease expired."""

    def ready(self) -> bool:
        """Someone reads the samples and someone commands torque: the drop may begin."""

    def log(self, level: str, text: str) -> None: ...

    def report(self) -> None:
        """Publish the diagnostics now."""


class PlantCore:
    """The simulated leg and its timing; ``clock()`` is monotonic wall time [s]."""

    def __init__(self, params: HopperParams, cfg: PlantConfig, port: PlantPort,
                 clock: Callable[[], float]) -> None:
        self.params, self.cfg, self.port, self.clock = params, cfg.check(params), port, clock
        self.lockstep = cfg.timing_mode == "lockstep"
        self.dt = 1.0 / cfg.control_rate
        self.sim = HybridSimulator(params)
        self.sensors = SensorSampler(params, SensorModel(enabled=cfg.sensor_noise,
                                                         seed=cfg.seed), self.dt)
        self.gate = CommandGate(params.tau_hat, self.dt)
        self.brake = RecorderPace(cfg.record_max_lag)
        self.counts = self.gate.counts
        self.controller = Peer("controller", "/hopper/torque_command", "/hopper/hop_summary")
        self.estimator = Peer("estimator", "/hopper/state", "/hopper/events")
        self.recorder = Peer("recorder", "/hopper/recorder/progress",
                             "/hopper/recorder/progress")
        self.paused = False
        self.reset()

    # -- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Drop again from rest at the drop height."""
        self.sim.reset(State(self.cfg.drop_height, 0.0, self.params.p_min, 0.0))
        self.sim.set_input(0.0)
        self.sensors.reset()
        self.cmd, self.cmd_t = 0.0, -math.inf  # realtime: the held command and its stamp
        self.pending: float | None = None  # lockstep: the answer that came while paused
        self.readers = self.writers = 0  # matched when the last sample went out
        self.started = self.degraded = self.finished = False
        self.rt_origin: float | None = None
        self.pace_origin: float | None = None  # lockstep_pace: wall time of sim time 0
        self.pace_held = False  # a sample waits for its time on the pace
        self.brake.cancel()
        self.waiting_since = self.sent_again_at = self.clock()

    @property
    def now_ns(self) -> int:
        return int(round(self.sim.t * 1e9))

    def publish_sample(self) -> None:
        """The sample of the current simulated time goes out."""
        x = self.sim.state
        values = (*self.sensors.sample(x, self.sim.phase), self.sim.applied_torque(),
                  float(self.sim.y[5]))
        ns = self.now_ns
        self.readers, self.writers = self.port.send_sample(ns, values)
        self.waiting_since = self.sent_again_at = self.clock()
        if self.pace_origin is None and self.cfg.lockstep_pace > 0.0:  # the schedule's start
            self.pace_origin = self.waiting_since - self.sim.t / self.cfg.lockstep_pace
        self.gate.sample_sent(ns, self.waiting_since)

    def step(self, torque: float) -> None:
        try:
            self.sim.set_input(torque)
            self.sim.advance(self.dt)
        except ModelError as exc:
            self.port.log("error", f"model failure, resetting: {exc}")
            self.reset()
        self.counts["steps"] += 1

    def reached_end(self) -> bool:
        """At run_until: stop stepping, say so on the diagnostics at once."""
        until = self.cfg.run_until
        if until > 0.0 and self.sim.t >= until - 0.5 * self.dt:
            if not self.finished:
                self.finished = True
                self.port.log("info", f"run_until = {until} s reached: holding")
                self.port.report()
            return True
        return False

    # -- inputs ---------------------------------------------------------------------------------
    def on_command(self, stamp: int, torque: float) -> None:
        """A command stamped ``stamp`` [ns]. Lockstep: the answer to the current sample
        advances the plant; realtime: it is held while fresh."""
        ok = self.gate.valid(torque)
        self.gate.command_received(stamp, self.clock())
        now = self.now_ns
        if not self.lockstep:
            if stamp > now or now - stamp > self.cfg.command_timeout * 1e9:
                self.counts["stale_stamp"] += 1
            elif ok:
                self.cmd, self.cmd_t = torque, stamp * 1e-9
            return
        if self.degraded and ok and 0 <= now - stamp <= BACK_WITHIN * 1e9:
            self.degraded = False
            self.port.log("info", "torque commands are back: lockstep resumes")
        if stamp != now:
            self.counts["stale_stamp"] += 1
            return
        if self.degraded or self.finished:
            return
        if self.paused:  # the answer is kept: it advances the plant once unpaused
            self.pending = torque if ok else 0.0
            return
        self.answer(torque if ok else 0.0)

    def answer(self, torque: float) -> None:
        """Lockstep: step with the current sample's answer and publish the next sample (held
        while it is ahead of ``lockstep_pace``: the tick sends it on time)."""
        self.step(torque)
        if not self.reached_end() and not self.brake.hold(self.sim.t):
            self.pace_held = self.ahead_of_pace()
            if not self.pace_held:
                self.publish_sample()

    def ahead_of_pace(self) -> bool:
        """With ``lockstep_pace``, whether the current sample is due later on the wall clock.
        Behind by more than PACE_SLACK (a hold, a pause, a slow chain) the schedule starts
        again from now: what was missed is not made up in a burst."""
        pace = self.cfg.lockstep_pace
        if pace <= 0.0:
            return False
        now = self.clock()
        if self.pace_origin is None or now - (self.pace_origin + self.sim.t / pace) > PACE_SLACK:
            self.pace_origin = now - self.sim.t / pace
        return now < self.pace_origin + self.sim.t / pace

    def recorder_progress(self, t: float) -> None:
        """The recorder wrote up to the sample at ``t`` [s]: a held sample may go out."""
        self.brake.progress(t)
        self.release_held()

    def recorder_ready(self) -> bool:
        """With ``wait_for_recorder`` in lockstep: the recorder has reported (it reads every
        stream of the chain); otherwise True."""
        return (not self.cfg.wait_for_recorder or not self.lockstep
                or self.brake.recorded is not None)

    def release_held(self) -> None:
        if self.brake.holding and self.brake.release(self.sim.t,
                                                     not self.port.gone(self.recorder)):
            self.publish_sample()

    def pause(self, paused: bool) -> None:
        self.paused = paused
        if not paused:
            self.waiting_since = self.sent_again_at = self.clock()
            if self.pending is not None:  # answered while paused (else the answer is coming)
                torque, self.pending = self.pending, None
                self.answer(torque)

    # -- timers ---------------------------------------------------------------------------------
    def lockstep_tick(self) -> None:
        """Start once someone listens and answers; then wait for each command for as long as
        the controller and the estimator live, and run on with zero torque once one is gone."""
        if self.paused or self.finished:
            return
        if self.brake.holding:  # waiting for the recorder, not for a command
            self.release_held()
            return
        if self.pace_held:  # waiting for its time, not for a command
            self.pace_held = self.ahead_of_pace()
            if not self.pace_held:
                self.publish_sample()
            return
        if not self.started:
            if self.port.ready():
                self.started = True
                self.publish_sample()
            return
        now = self.clock()
        if self.degraded:
            # nobody answers: zero torque at about real time, so the hopper settles passively
            n = min(int((now - self.waiting_since) * self.cfg.degraded_pace / self.dt),
                    MAX_CATCH_UP)
            for _ in range(n):
                self.step(0.0)
                if self.reached_end():
                    return
                self.publish_sample()
            return
        if now - self.waiting_since < LOOK_AFTER:  # the answer is usually on its way
            return
        readers, writers = self.port.matched()
        if (readers > self.readers or writers > self.writers
                or now - self.sent_again_at >= SEND_AGAIN_AFTER):
            # one side matched after the sample (or its answer) went out and may have missed
            # it, or a message of the chain was lost before its reader matched: the same bytes
            self.port.send_again()
            self.counts["samples_sent_again"] += 1
            self.sent_again_at = now
        self.readers, self.writers = readers, writers
        lost = [p.name for p in (self.controller, self.estimator) if self.port.gone(p)]
        if lost:
            self.counts["timeouts"] += 1
            self.degraded = True
            self.port.log("warning", f"{' and '.join(lost)} gone (left the graph or its "
                          "liveliness lease expired): zero torque until commands come back")
            self.step(0.0)
            if not self.reached_end():
                self.publish_sample()

    def realtime_tick(self) -> None:
        """Keep simulated time on the clock: a late tick takes the steps it missed (counted)."""
        if self.paused or self.finished or not (self.started or self.port.ready()):
            self.rt_origin = None
            return
        self.started = True
        now = self.clock()
        if self.rt_origin is None:
            self.rt_origin = now - self.sim.t
        behind = int((now - self.rt_origin - self.sim.t) / self.dt)
        if behind > 1:
            self.counts["late_ticks"] += behind - 1
        for _ in range(max(1, min(behind, MAX_CATCH_UP))):
            fresh = self.sim.t - self.cmd_t <= self.cfg.command_timeout
            if not fresh and self.cmd_t > -math.inf:
                self.counts["timeouts"] += 1
                self.cmd_t = -math.inf
                self.port.log("warning", "torque command stale: zero torque")
            self.step(self.cmd if fresh else 0.0)
            if self.reached_end():
                return
            self.publish_sample()
        if behind > MAX_CATCH_UP:  # far behind (the machine stalled): start the clock again
            self.rt_origin = now - self.sim.t

    def let_recorder_catch_up(self, take: Callable[[], float | None],
                              sleep: Callable[[float], None], limit: float) -> None:
        """Stopping: wait up to ``limit`` [s] until the recorder is within its report interval
        of the last sample; ``take()`` gives the next progress report's time or None."""
        end = self.clock() + limit
        while (self.brake.recorded is not None and self.clock() < end
               and self.brake.recorded < self.sim.t - (RECORDER_REPORT + 5) * self.dt):
            t = take()
            if t is None:
                sleep(0.005)
            else:
                self.brake.progress(t)

    # -- diagnostics ----------------------------------------------------------------------------
    def diagnostics(self) -> tuple[bool, str, dict[str, str]]:
        """(warn, message, values) for the plant's diagnostic status."""
        bad = self.counts["rejected_nonfinite"] + self.counts["rejected_absurd"]
        values = {**self.gate.stats(), "recorder_holds": str(self.brake.holds),
                  "recorder_given_up": str(self.brake.abandoned),
                  "sim_time": f"{self.sim.t:.6f}", "monotonic_time": f"{self.clock():.6f}",
                  "finished": str(self.finished).lower()}
        warn = bool(bad or self.counts["timeouts"])
        return warn, f"t = {self.sim.t:.3f} s, {bad} commands rejected", values
