"""LegDriver against the emulated device through an in-memory link (no pty, no ROS): the
safety rules of the driver, each on its own."""

import math
import struct

import pytest

from hopper_hw import odrive_ascii as oa
from hopper_hw.device import Device, DeviceConfig
from hopper_hw.driver_core import DriverConfig, LegDriver
from hopper_hw.motor import LinkError, ODriveAscii
from hopper_sim.params import HopperParams

PRM = HopperParams()


class Clock:
    t = 0.0


class MemoryLink:
    """The device on the other end of a wire that can be cut."""

    timeout = 0.002  # s: how long a resync waits for its answer
    line_time = 1e-4  # s a line takes on the wire

    def __init__(self, device, clock):
        self.device, self.clock = device, clock
        self.replies: list[bytes] = []
        self.plugged, self.is_open = True, False
        self.sent: list[bytes] = []

    def open(self):
        if not self.plugged:
            raise LinkError("cannot open: no such device")
        self.is_open = True

    def close(self):
        self.is_open = False

    def _check(self):
        if not (self.plugged and self.is_open):
            raise LinkError("port gone")

    def write(self, data):
        self._check()
        for line in data.split(b"\n")[:-1]:
            self.sent.append(line)
            self.clock.t += self.line_time
            r = self.device.handle_line(line, self.clock.t)
            if r is not None:
                self.replies.append(r)

    def readline(self):
        self._check()
        return self.replies.pop(0) if self.replies else b""

    def flush_input(self):
        self.replies.clear()


def make(**cfg):
    clock = Clock()
    dev = Device(PRM)
    link = MemoryLink(dev, clock)
    drv = LegDriver(ODriveAscii(link), PRM, DriverConfig(**cfg))
    drv.writers(True, False, SOLE)
    return drv, dev, link, clock


SOLE = "/controller is the only publisher of /hopper/torque_command"


def torques_sent(link):
    return [float(ln.split()[2]) for ln in link.sent if ln.startswith(b"c 0")]


def test_starts_disarmed_and_configures_the_device():
    drv, dev, link, clock = make()
    assert drv.tick(0.0) is not None and drv.state_name() == "disarmed"
    a = dev.axes[0]
    # the watchdog's timeout is set, the watchdog itself not enabled: nothing feeds it yet
    assert a.current_state == oa.AXIS_STATE_IDLE and not a.enable_watchdog
    assert a.watchdog_timeout == pytest.approx(0.1) and a.torque_lim == pytest.approx(1.78)
    assert not drv.command(0.5, 0.001, 0.001)  # disarmed: nothing sent
    assert torques_sent(link) == []


def test_armed_commands_reach_the_motor_limited_and_bad_ones_never_do():
    drv, dev, link, clock = make(torque_limit=1.0)
    drv.tick(0.0)
    drv.arm("test", 0.0)
    assert dev.axes[0].current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL
    n0 = len(torques_sent(link))
    for bad in (math.nan, math.inf, 1e9):
        assert not drv.command(bad, 0.001, 0.001)
    assert len(torques_sent(link)) == n0  # never sent
    assert drv.command(1.5, 0.001, 0.001)
    assert torques_sent(link)[-1] == pytest.approx(1.0)  # clamped to the configured limit
    assert not drv.command(0.5, 0.05, 0.002)  # a stamp older than command_timeout
    assert drv.counts["stale_stamp"] == 1
    assert drv.guard.counts["rejected_nonfinite"] == 2 and drv.guard.counts["clamped"] == 1


def test_no_fresh_command_sends_zero_torque_within_the_host_timeout():
    drv, dev, link, clock = make(command_timeout=0.02)
    drv.tick(0.0)
    drv.arm("test", 0.0)
    drv.command(0.8, 0.001, 0.001)
    assert dev.axes[0].input_torque == pytest.approx(0.8)
    for k in range(1, 40):  # 1 kHz ticks, no command after t = 1 ms
        clock.t = 0.001 * k
        drv.tick(clock.t)
        if dev.axes[0].input_torque == 0.0:
            break
    assert 0.02 <= clock.t <= 0.023 and drv.counts["timeouts"] == 1
    assert dev.axes[0].current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL  # still fed


def test_a_lost_port_disarms_and_reconnects_with_backoff_staying_disarmed():
    drv, dev, link, clock = make()
    drv.tick(0.0)
    drv.arm("test", 0.0)
    link.plugged = False
    assert drv.tick(0.001) is None and drv.state_name() == "disconnected"
    attempts = []
    for k in range(2, 900):  # 9 s of ticks, port still gone: attempts thin out
        t = 0.01 * k
        before = drv.next_attempt
        drv.tick(t)
        if drv.next_attempt != before:
            attempts.append(t)
    gaps = [b - a for a, b in zip(attempts, attempts[1:])]
    assert gaps == sorted(gaps) and gaps[-1] == pytest.approx(2.0, abs=0.011)
    link.plugged = True
    clock.t = 10.0
    assert drv.tick(10.0) is not None and drv.state_name() == "disarmed"
    assert not drv.command(0.5, 0.001, 10.001)  # not armed again by itself
    assert drv.counts["link_lost"] == 1 and drv.counts["connects"] == 2


def test_estop_latches_until_armed_again_and_the_device_idles():
    drv, dev, link, clock = make(arm_on_start=True)
    drv.tick(0.0)
    assert drv.command(0.3, 0.001, 0.001) and drv.state_name() == "armed"  # arm_on_start
    drv.estop()
    assert drv.state_name() == "estop" and dev.torque_output() == 0.0
    dev.advance(clock.t + 0.002)  # the idle request is taken up on the board's next poll
    assert dev.axes[0].current_state == oa.AXIS_STATE_IDLE and not dev.axes[0].enable_watchdog
    assert not drv.command(0.3, 0.001, 2.0)  # arm_on_start does not undo an e-stop
    drv.arm("operator", 2.0)
    assert drv.state_name() == "armed" and drv.command(0.3, 0.001, 2.001)


def test_arm_on_start_waits_for_the_recorder_where_told_to():
    drv, dev, link, clock = make(arm_on_start=True, wait_for_recorder=True)
    drv.tick(0.0)
    for k in range(3):  # valid commands, but no recorder reads the chain yet: none is sent
        assert not drv.command(0.3, 0.001, 0.001 + 0.002 * k)
    assert drv.state_name() == "disarmed" and torques_sent(link) == []
    assert dev.axes[0].current_state == oa.AXIS_STATE_IDLE
    assert sum("waiting for the recorder" in text for _lvl, text in drv.notices) == 1
    assert drv.report(0.009)["armed_for"] == ""
    drv.recorder_ready = True  # the node saw the recorder's latched "ready"
    assert drv.command(0.3, 0.001, 0.01) and drv.state_name() == "armed"
    assert float(drv.report(2.5)["armed_for"]) == pytest.approx(2.49)  # what the launcher times
    assert torques_sent(link)[-1] == pytest.approx(0.3)
    # without the setting, the first valid command arms as before
    drv2, _dev, _link, _clock = make(arm_on_start=True)
    drv2.tick(0.0)
    assert drv2.command(0.3, 0.001, 0.001) and drv2.state_name() == "armed"


def test_device_errors_disarm_the_driver_and_are_reported():
    drv, dev, link, clock = make()
    drv.tick(0.0)
    drv.arm("test", 0.0)
    clock.t = 0.5  # nobody fed the watchdog for 0.5 s
    drv.next_status = 0.0
    drv.last_cmd = 0.5  # (and no host timeout either: isolate the device's reaction)
    drv.tick(0.5)
    assert drv.state_name() == "disarmed" and drv.counts["device_disarmed"] == 1
    assert drv.report(0.0)["device_errors"] == "axis0.error = 0x800 (WATCHDOG_TIMER_EXPIRED)"


def test_a_reply_lost_mid_stream_is_resynced_not_mistaken():
    drv, dev, link, clock = make()
    drv.tick(0.0)
    link.replies.append(b"9.999999 9.999999\r\n")  # a stale reply from an earlier request
    s = drv.tick(0.001)  # the stale line fails its checksum: resync, no sample
    assert s is None and drv.device.counts["bad_replies"] == 1
    s = drv.tick(0.002)
    assert s is not None and s.z == pytest.approx(0.70, abs=1e-4)


def test_failed_reads_send_zero_torque_and_keep_the_watchdog_fed():
    drv, dev, link, clock = make(watchdog_timeout=0.1)
    drv.tick(0.0)
    drv.arm("test", 0.0)
    drv.command(0.8, 0.0, 0.0)
    real_readline, lost = link.readline, {"on": True}
    link.readline = lambda: b"" if lost["on"] else real_readline()  # every reply lost
    for k in range(1, 301):  # 0.3 s of failed reads, three watchdog periods
        clock.t = 0.001 * k
        assert drv.tick(clock.t) is None
    assert torques_sent(link)[-1] == 0.0 and dev.axes[0].input_torque == 0.0
    assert drv.counts["zero_after_failed_read"] == 300 and drv.armed
    assert dev.axes[0].current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL  # fed all along
    lost["on"] = False
    link.replies.clear()  # what the cut line swallowed
    clock.t = 0.301
    assert drv.tick(clock.t) is not None  # readings again, still armed
    assert drv.armed and drv.counts["samples"] == 2


def test_bad_configuration_names_itself():
    with pytest.raises(ValueError, match=r"command_timeout = 0.0: allowed range is"):
        DriverConfig(command_timeout=0.0)
    with pytest.raises(ValueError, match=r"torque_limit = 1.78: allowed range is"):
        LegDriver(None, PRM.replace(tau_hat=1.0), DriverConfig())


def test_every_torque_written_is_noted_with_its_time_and_a_sample_with_its_read():
    drv, dev, link, clock = make(command_timeout=0.02)
    ticks = iter(range(1000, 10**6, 7))
    drv.wall_ns = lambda: next(ticks)  # a clock that moves 7 ns per reading
    drv.tick(0.0)
    assert drv.read_ns == 1003  # the middle of the read: readings 1000 and 1007
    drv.arm("test", 0.0)
    assert drv.command(0.8, 0.001, 0.001)
    assert not drv.command(math.nan, 0.001, 0.001)  # refused: not written, not noted
    assert [tau for _, tau in drv.sent] == [0.8]
    clock.t = 0.03
    drv.tick(clock.t)  # stale: zero torque, written and noted
    drv.disarm()       # idle: no torque from here on, noted as zero
    taus = [tau for _, tau in drv.sent]
    assert taus == [0.8, 0.0, 0.0] and 0.8 in torques_sent(link)
    times = [ns for ns, _ in drv.sent]
    assert times == sorted(times) and times[0] > 1007


def test_arming_feeds_enables_clears_requests_and_waits_for_closed_loop():
    drv, dev, link, clock = make()
    drv.tick(0.0)
    link.line_time = 2e-5  # a fast wire: the board's 1 ms poll comes many lines later
    start = len(link.sent)
    drv.arm("test", 0.0)
    lines = [ln.split(b"*")[0].strip() for ln in link.sent[start:]]
    order = [lines.index(x) for x in (b"r axis0.motor.is_calibrated", b"u 0",
                                      b"w axis0.config.enable_watchdog 1", b"sc",
                                      b"w axis0.requested_state 8")]
    assert order == sorted(order)
    polls = lines[order[-1]:].count(b"r axis0.current_state")
    assert polls >= 5  # the request is taken up on the board's next 1 ms poll, not at once
    assert dev.axes[0].current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL
    assert dev.axes[0].enable_watchdog and dev.axes[0].error == 0


def test_an_uncalibrated_board_is_not_armed_and_says_why():
    clock = Clock()
    dev = Device(PRM, DeviceConfig(calibrated=False))
    link = MemoryLink(dev, clock)
    drv = LegDriver(ODriveAscii(link), PRM, DriverConfig())
    drv.writers(True, False, SOLE)
    drv.tick(0.0)
    with pytest.raises(oa.ProtocolError, match="not calibrated"):
        drv.arm("test", 0.0)
    assert not any(ln.startswith(b"w axis0.requested_state 8") for ln in link.sent)
    assert drv.state_name() == "disarmed"


def test_an_unsupported_firmware_is_refused_at_connect_with_the_versions_it_speaks():
    clock = Clock()
    dev = Device(PRM, DeviceConfig(firmware=(0, 4, 12)))
    drv = LegDriver(ODriveAscii(MemoryLink(dev, clock)), PRM, DriverConfig())
    assert drv.tick(0.0) is None and drv.state_name() == "disconnected"
    assert any("firmware 0.4.12 is not supported" in text and "0.5.3 to 0.5.6" in text
               for _, text in drv.notices)


def test_an_idle_disarmed_driver_does_not_latch_a_watchdog_error_in_30_s():
    drv, dev, link, clock = make()
    for k in range(30_000):  # 30 s of 1 kHz ticks, disarmed
        clock.t = 0.001 * k
        assert drv.tick(clock.t) is not None
    assert dev.axes[0].error == 0 and drv.device_errors == {}
    assert dev.axes[0].watchdog_timeout == pytest.approx(0.1)  # configured all along
    drv.arm("test", clock.t)
    assert drv.state_name() == "armed"


def test_an_error_code_the_firmware_may_have_cut_is_said_to_be():
    drv, dev, link, clock = make(status_period=0.01)
    drv.tick(0.0)
    dev.axes[0].motor_error = 2 ** 40  # 13 digits: the board prints 9 of them
    clock.t = 0.02
    drv.tick(clock.t)
    assert drv.device_errors["axis0.motor.error"] == int(str(2 ** 40)[:9])
    assert any("axis0.motor.error" in text and "cut short" in text for _, text in drv.notices)


def test_a_value_read_back_as_the_firmware_cuts_it_is_taken():
    drv, dev, link, clock = make()
    drv.tick(0.0)
    drv.device.write_property("axis0.motor.config.torque_lim", 123.456789)  # reads 123.45678
    with pytest.raises(oa.ProtocolError, match="not implemented"):
        drv.device.write_property("axis0.current_state", 8)  # not writable: the board says so


# -- firmware 0.6.11 over ASCII ----------------------------------------------------------------

class RecordingLink(MemoryLink):
    def __init__(self, device, clock):
        super().__init__(device, clock)
        self.writes: list[bytes] = []

    def write(self, data):
        self.writes.append(data)
        super().write(data)


def make06(**cfg):
    clock = Clock()
    dev = Device(PRM, DeviceConfig(firmware=(0, 6, 11), calibrated=cfg.pop("calibrated", True)))
    link = RecordingLink(dev, clock)
    drv = LegDriver(ODriveAscii(link), PRM, DriverConfig(**cfg))
    drv.writers(True, False, SOLE)
    return drv, dev, link, clock


def test_on_06_the_driver_uses_its_property_map_one_request_at_a_time():
    drv, dev, link, clock = make06(status_period=0.01)
    assert drv.tick(0.0) is not None and drv.state_name() == "disarmed", drv.notices
    a = dev.axes[0]
    # the torque limit as a current limit over the board's torque constant
    assert a.current_lim == pytest.approx(1.78 / a.torque_constant)
    assert a.vel_limit == pytest.approx(drv.velocity_limit()) and not a.enable_watchdog
    # never two requests with replies in one write (0.6 may drop the second reply)
    for data in link.writes:
        asks = [ln for ln in data.split(b"\n") if ln.startswith((b"r ", b"f "))]
        assert len(asks) <= 1, data
    drv.arm("test", 0.0)
    assert drv.state_name() == "armed" and a.enable_watchdog
    a.controller_error |= oa.CONTROLLER_ERROR_OVERSPEED
    a.error |= oa.AXIS_ERROR_CONTROLLER_FAILED
    clock.t = 0.02
    drv.tick(clock.t)
    clock.t = 0.04
    drv.tick(clock.t)
    assert drv.state_name() == "disarmed"
    assert drv.device_errors["axis0.active_errors"] == 0x8000  # VELOCITY_LIMIT_VIOLATION
    assert drv.device_errors["axis0.disarm_reason"] == 0x8000
    assert "VELOCITY_LIMIT_VIOLATION" in drv.report(0.0)["device_errors"]


def test_on_06_an_uncalibrated_board_is_refused_with_its_procedure_result():
    drv, dev, link, clock = make06(calibrated=False)
    drv.tick(0.0)
    with pytest.raises(oa.ProtocolError, match="procedure_result NOT_CALIBRATED"):
        drv.arm("test", 0.0)
    assert drv.state_name() == "disarmed" and not dev.axes[0].enable_watchdog


def test_arms_only_as_the_sole_commander_and_a_foreign_publisher_disarms():
    drv, dev, link, clock = make()
    drv.writers(False, False, "no publisher of /hopper/torque_command")
    drv.tick(0.0)
    with pytest.raises(oa.ProtocolError, match="no publisher"):
        drv.arm("test", 0.0)
    drv.writers(True, False, SOLE)
    drv.arm("test", 0.0)
    assert drv.command(0.5, 0.0, 0.0) and drv.state_name() == "armed"
    sent = len(torques_sent(link))
    drv.writers(False, True, "/intruder publishes /hopper/torque_command too")
    assert drv.state_name() == "disarmed" and dev.axes[0].requested_state == oa.AXIS_STATE_IDLE
    assert not drv.command(0.777, 0.0, 0.001)  # perhaps the intruder's: refused
    assert 0.777 not in torques_sent(link) and drv.counts["refused_publishers"] == 1
    assert drv.counts["foreign_publishers"] == 1
    assert torques_sent(link)[sent:] == [0.0]  # the disarm's zero, nothing else
    assert any("only the configured controller" in t for _, t in drv.notices)
    drv.writers(False, False, "a publisher not identified yet", pending=True)
    assert not drv.command(0.5, 0.0, 0.0015)  # not taken while a writer is unknown
    drv.writers(True, False, SOLE)  # gone again: still disarmed until asked
    assert not drv.command(0.5, 0.0, 0.002) and drv.state_name() == "disarmed"
    drv.arm("test", 0.003)
    assert drv.command(0.5, 0.0, 0.004)


class EchoingAscii(ODriveAscii):
    """The emulated board's device as a transport that echoes each torque command with the
    time it went out (as a CAN bus hands a sender its own frames): the test says which echoes
    come back, and when."""

    def __init__(self, link, wall):
        super().__init__(link)
        self.wall = wall
        self.back: list[tuple[bytes, int]] = []

    def set_torque(self, torque):
        super().set_torque(torque)
        self.wall[0] += 1000  # the host's clock after the write: the sending thread's turn
        return struct.pack("<f", torque)

    def torque_echoes(self):
        got, self.back = self.back, []
        return got


def test_torques_are_timed_by_their_echoes_in_the_order_written():
    clock = Clock()
    link = MemoryLink(Device(PRM), clock)
    wall = [10**9]
    dev = EchoingAscii(link, wall)
    drv = LegDriver(dev, PRM, DriverConfig(command_timeout=0.02))
    drv.writers(True, False, SOLE)
    drv.wall_ns = lambda: wall[0]

    def write(tau):
        before = wall[0]
        assert drv.command(tau, 0.001, clock.t)
        return before

    drv.tick(0.0)
    drv.arm("test", 0.0)
    drv.sent.clear()
    b = write(0.8)
    assert drv.sent == []  # awaited: its echo has not come
    dev.back.append((struct.pack("<f", 0.8), b + 40))
    drv.settle_writes()
    assert drv.sent == [(b + 40, 0.8)]  # the echo's time, not the host's after the write
    # an echo lost: that write keeps the host's time; the one after it gets its echo's;
    # both in the order written
    b1, b2 = write(0.5), write(0.6)
    dev.back.append((struct.pack("<f", 0.6), b2 + 30))
    drv.settle_writes()
    assert drv.sent[1:] == [(b1 + 1000, 0.5), (b2 + 30, 0.6)], drv.sent
    assert drv.counts["torques_unechoed"] == 1
    # an echo from before a write (a zero the device itself sent while arming) is not its
    # echo: the write waits, and after ECHO_WAIT_NS keeps the host's time
    b3 = write(0.0)
    dev.back.append((struct.pack("<f", 0.0), b3 - 500))
    drv.settle_writes()
    assert len(drv.sent) == 3
    wall[0] += drv.ECHO_WAIT_NS + 1
    drv.settle_writes()
    assert drv.sent[3] == (b3 + 1000, 0.0) and drv.counts["torques_unechoed"] == 2
    # a disarm's zero (no frame, no echo) comes after a write still awaited, not before it
    b4 = write(0.7)
    drv.disarm()
    assert drv.sent[4:] == []
    dev.back.append((struct.pack("<f", 0.7), b4 + 20))
    drv.settle_writes()
    assert [tau for _, tau in drv.sent[4:]] == [0.7, 0.0]
    assert drv.sent[4][0] == b4 + 20 and drv.sent[5][0] >= drv.sent[4][0]


def test_the_command_topics_publishers_arm_only_the_configured_controller_alone():
    from hopper_hw.driver_core import UNKNOWN_NODE, command_writers

    topic = "/hopper/torque_command"
    assert command_writers([("/", "controller")], "/controller", topic) == (
        True, False, "/controller is the only publisher of /hopper/torque_command", False)
    sole, foreign, why, pending = command_writers([], "/controller", topic)
    assert (sole, foreign, pending) == (False, False, False) and "no publisher" in why
    # another node beside it, or a second node of the same name: foreign, never sole
    sole, foreign, why, _ = command_writers([("/", "controller"), ("/lab", "teleop")],
                                            "/controller", topic)
    assert (sole, foreign) == (False, True) and why.startswith("/lab/teleop publishes")
    sole, foreign, why, _ = command_writers([("/", "controller")] * 2, "/controller", topic)
    assert (sole, foreign) == (False, True) and "2 publishers named /controller" in why
    # a writer whose node is not known yet holds the commands back, but is no intruder
    sole, foreign, why, pending = command_writers([("/", "controller"), ("/", UNKNOWN_NODE)],
                                                  "/controller", topic)
    assert (sole, foreign, pending) == (False, False, True) and "not identified" in why
    # the namespace counts: /ns/controller is not /controller
    sole, foreign, _, _ = command_writers([("/ns", "controller")], "/controller", topic)
    assert (sole, foreign) == (False, True)
