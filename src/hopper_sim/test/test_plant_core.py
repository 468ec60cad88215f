"""The plant's timing policy with a fake clock and a fake node: lockstep waits however long
the answer takes, a gone peer degrades to zero torque, realtime follows the clock."""

import math

import pytest

from hopper_sim.params import HopperParams, ParameterError
from hopper_sim.peers import Peer
from hopper_sim.plant_core import (
    LOOK_AFTER,
    MAX_CATCH_UP,
    SEND_AGAIN_AFTER,
    PlantConfig,
    PlantCore,
)

PRM = HopperParams()


class FakeNode:
    """The plant's port: records what goes out; the test sets who is matched and gone."""

    def __init__(self) -> None:
        self.samples: list[tuple[int, tuple]] = []
        self.again = 0
        self.readers, self.writers = 1, 1
        self.gone_names: set[str] = set()
        self.logs: list[tuple[str, str]] = []
        self.reports = 0
        self.is_ready = True

    def send_sample(self, ns, values):
        self.samples.append((ns, values))
        return self.readers, self.writers

    def send_again(self):
        self.again += 1

    def matched(self):
        return self.readers, self.writers

    def gone(self, peer: Peer) -> bool:
        return peer.name in self.gone_names

    def ready(self):
        return self.is_ready

    def log(self, level, text):
        self.logs.append((level, text))

    def report(self):
        self.reports += 1


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _plant(**cfg):
    node, clock = FakeNode(), Clock()
    return PlantCore(PRM, PlantConfig(**cfg), node, clock), node, clock


def test_lockstep_starts_when_ready_and_steps_once_per_answer():
    core, node, clock = _plant()
    node.is_ready = False
    core.lockstep_tick()
    assert node.samples == []
    node.is_ready = True
    core.lockstep_tick()
    assert [ns for ns, _ in node.samples] == [0]
    core.on_command(0, 0.5)
    assert [ns for ns, _ in node.samples] == [0, 1_000_000]
    assert core.sim.t == pytest.approx(1e-3) and core.counts["steps"] == 1
    # the sample after reports the command that the step held (its last field)
    assert node.samples[-1][1][-1] == 0.5
    core.on_command(0, 0.7)  # a second answer to an old sample changes nothing
    assert core.counts["stale_stamp"] == 1 and core.counts["steps"] == 1


def test_lockstep_waits_for_a_living_controller_however_long_it_takes():
    core, node, clock = _plant()
    core.lockstep_tick()
    for _ in range(50):  # an hour of wall time without an answer
        clock.t += 72.0
        core.lockstep_tick()
    assert core.counts["steps"] == 0 and not core.degraded and len(node.samples) == 1
    core.on_command(0, 0.0)
    assert core.counts["steps"] == 1


def test_a_gone_controller_gives_zero_torque_at_the_degraded_pace_then_lockstep_again():
    core, node, clock = _plant(degraded_pace=1.0)
    core.lockstep_tick()
    clock.t += LOOK_AFTER / 2
    node.gone_names = {"controller"}
    core.lockstep_tick()
    assert not core.degraded  # not looked at before LOOK_AFTER
    clock.t += LOOK_AFTER
    core.lockstep_tick()
    assert core.degraded and core.counts["timeouts"] == 1 and core.counts["steps"] == 1
    assert any("controller gone" in text for _, text in node.logs)
    clock.t += 0.0055  # 5.5 ms of wall time: 5 zero-torque steps at pace 1
    core.lockstep_tick()
    assert core.counts["steps"] == 6
    assert core.sim.commanded_torque() == 0.0
    clock.t += 10.0  # a stalled machine: at most MAX_CATCH_UP steps a tick
    core.lockstep_tick()
    assert core.counts["steps"] == 6 + MAX_CATCH_UP
    node.gone_names = set()
    core.on_command(core.now_ns, 0.3)  # a command for the current sample: back in lockstep
    assert not core.degraded and core.counts["steps"] == 7 + MAX_CATCH_UP


def test_a_reader_that_matched_after_the_sample_gets_it_again():
    core, node, clock = _plant()
    core.lockstep_tick()
    clock.t += 2 * LOOK_AFTER
    core.lockstep_tick()
    assert node.again == 0
    node.readers = 2  # an estimator matched after someone else listened
    clock.t += 2 * LOOK_AFTER
    core.lockstep_tick()
    assert node.again == 1 and core.counts["samples_sent_again"] == 1
    core.lockstep_tick()
    assert node.again == 1  # once per new match


def test_a_sample_without_an_answer_goes_out_again_until_answered():
    """A message of the chain lost before its reader matched (a late node): the same bytes
    again every SEND_AGAIN_AFTER, the physics untouched."""
    core, node, clock = _plant()
    core.lockstep_tick()
    clock.t += SEND_AGAIN_AFTER / 2
    core.lockstep_tick()
    assert node.again == 0
    clock.t += SEND_AGAIN_AFTER / 2
    core.lockstep_tick()
    assert node.again == 1
    clock.t += SEND_AGAIN_AFTER / 4
    core.lockstep_tick()
    assert node.again == 1  # not again before another SEND_AGAIN_AFTER
    clock.t += SEND_AGAIN_AFTER
    core.lockstep_tick()
    assert node.again == 2 and core.counts["steps"] == 0 and not core.degraded
    core.on_command(0, 0.3)
    core.on_command(0, 0.3)  # the chain answered the repeat too: counted, not stepped
    assert core.counts["steps"] == 1 and core.counts["stale_stamp"] == 1


def test_paused_keeps_the_answer_and_steps_with_it_on_unpause():
    core, node, clock = _plant()
    core.lockstep_tick()
    core.pause(True)
    core.on_command(0, 0.4)
    assert core.counts["steps"] == 0
    core.pause(False)
    assert core.counts["steps"] == 1 and node.samples[-1][1][-1] == 0.4
    assert len(node.samples) == 2  # no duplicate of the sample that was paused on


def _answered_at_once(core, node, clock, seconds, dt_wall=0.0001, tick=0.002):
    """Answer every sample 0.1 ms of wall time after it goes out, tick the plant every 2 ms,
    for ``seconds`` of wall time: the (wall time, stamp) of each sample sent."""
    core.lockstep_tick()
    sent, next_tick, end = [(clock.t, node.samples[0][0])], clock.t + tick, clock.t + seconds
    while clock.t < end:
        clock.t += dt_wall
        n = len(node.samples)
        core.on_command(node.samples[-1][0], 0.3)
        if clock.t >= next_tick:
            next_tick += tick
            core.lockstep_tick()
        sent += [(clock.t, ns) for ns, _ in node.samples[n:]]
    return sent


def test_a_paced_lockstep_keeps_to_its_pace_and_to_the_same_samples():
    free, fnode, fclock = _plant()
    fast = _answered_at_once(free, fnode, fclock, 0.5)
    assert len(fast) > 4000  # unpaced: a sample per answer, 10 simulated s per wall s
    core, node, clock = _plant(lockstep_pace=1.0)
    start = clock.t
    sent = _answered_at_once(core, node, clock, 2.0)
    # real time: a sample is never sent before its time, and falls at most a tick behind it
    lag = [wall - start - ns * 1e-9 for wall, ns in sent]
    assert min(lag) >= 0.0 and max(lag) <= 0.002 + 1e-6, (min(lag), max(lag))
    assert 1990 <= len(sent) <= 2001
    # the same samples, bit for bit: the pace moves wall time only
    assert node.samples == fnode.samples[:len(node.samples)]
    # a stall of the chain (5 s without an answer) is not made up in a burst
    clock.t += 5.0
    resumed = _answered_at_once(core, node, clock, 1.0)
    assert 990 <= len(resumed) <= 1001, len(resumed)


def test_a_bad_command_is_refused_and_zero_torque_steps_instead():
    core, node, clock = _plant()
    core.lockstep_tick()
    core.on_command(0, math.nan)
    core.on_command(1_000_000, 1e6)
    assert core.counts["rejected_nonfinite"] == 1 and core.counts["rejected_absurd"] == 1
    assert [v[-1] for _, v in node.samples[1:]] == [0.0, 0.0]


def test_run_until_holds_and_reports_at_once():
    core, node, clock = _plant(run_until=0.003)
    core.lockstep_tick()
    for _ in range(5):
        core.on_command(core.now_ns, 0.0)
    assert core.sim.t == pytest.approx(0.003) and core.finished and node.reports == 1
    assert len(node.samples) == 3  # 0, 1, 2 ms: the sample at 3 ms is not sent


def test_the_recorder_brake_holds_a_sample_until_it_catches_up_or_is_gone():
    core, node, clock = _plant(record_max_lag=0.002)
    core.lockstep_tick()
    core.recorder_progress(0.0)
    for _ in range(3):
        core.on_command(core.now_ns, 0.0)
    assert core.brake.holding and len(node.samples) == 3  # the 3 ms sample is held
    core.lockstep_tick()
    assert core.brake.holding
    core.recorder_progress(0.002)
    assert not core.brake.holding and len(node.samples) == 4
    for _ in range(3):
        core.on_command(core.now_ns, 0.0)
    assert core.brake.holding
    node.gone_names = {"recorder"}
    core.lockstep_tick()
    assert not core.brake.holding and core.brake.abandoned == 1


def test_realtime_follows_the_clock_and_counts_late_ticks_and_stale_commands():
    core, node, clock = _plant(timing_mode="realtime", command_timeout=0.002)
    core.realtime_tick()
    assert core.counts["steps"] == 1
    core.on_command(core.now_ns, 0.8)
    clock.t += 0.001
    core.realtime_tick()
    assert core.sim.commanded_torque() == 0.8
    clock.t += 0.0055  # 4 periods behind: the missed steps are taken, the command goes stale
    core.realtime_tick()
    assert core.counts["late_ticks"] == 3 and core.counts["steps"] == 6
    assert core.counts["timeouts"] == 1 and core.sim.commanded_torque() == 0.0
    core.on_command(core.now_ns - 5_000_000, 0.8)  # older than command_timeout
    assert core.counts["stale_stamp"] == 1


@pytest.mark.parametrize(("cfg", "match"), [
    ({"timing_mode": "fast"}, r"timing_mode = 'fast': allowed: lockstep, realtime"),
    ({"drop_height": 0.5}, r"drop_height = 0.5: allowed range is \[l0 = 0.595, 5.0\] m"),
])
def test_bad_configurations_are_refused_by_name(cfg, match):
    with pytest.raises(ParameterError, match=match):
        _plant(**cfg)


def test_stopping_waits_for_a_recorder_behind_but_not_forever():
    core, node, clock = _plant()
    core.sim.t = 1.0
    core.brake.progress(0.5)
    reports = iter([0.6, None, 0.99])

    def sleep(dt):
        clock.t += dt

    core.let_recorder_catch_up(lambda: next(reports, None), sleep, 2.0)
    assert core.brake.recorded == 0.99
    core.brake.progress(0.5)
    start = clock.t
    core.let_recorder_catch_up(lambda: None, sleep, 2.0)
    assert clock.t - start == pytest.approx(2.0, abs=0.01)
