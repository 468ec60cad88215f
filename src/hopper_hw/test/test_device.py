"""The emulated ODrive: replies byte for byte, and the device behaviour the driver relies on."""

import pytest

from hopper_hw import odrive_ascii as oa
from hopper_hw.device import Device, DeviceConfig
from hopper_sim.params import HopperParams

PRM = HopperParams()


def ask(dev, cmd, now=0.0, with_checksum=True):
    return dev.handle_line(oa.frame(cmd, with_checksum).rstrip(b"\n"), now)


def armed_device(now=0.0):
    """A board armed as the driver arms it: torque mode, the watchdog's timeout, a feed, the
    watchdog enabled, closed loop requested; taken up on the next 1 ms poll."""
    dev = Device(PRM)
    for cmd in ("w axis0.controller.config.control_mode 1", "w axis0.config.watchdog_timeout 0.1",
                "w axis0.controller.config.vel_limit 58.3", "u 0",
                "w axis0.config.enable_watchdog 1", "w axis0.requested_state 8"):
        assert ask(dev, cmd, now) is None
    dev.advance(now + 0.002)
    assert dev.axes[0].current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL
    return dev


def test_reply_bytes_with_and_without_checksum():
    dev = Device(PRM)
    assert ask(dev, "r axis0.current_state", with_checksum=False) == b"1\r\n"
    assert ask(dev, "r axis0.current_state") == b"1*%d\r\n" % ord("1")
    assert ask(dev, "f 7", with_checksum=False) == b"invalid motor 7\r\n"
    assert ask(dev, "r axis0.nope", with_checksum=False) == b"invalid property\r\n"
    assert ask(dev, "x", with_checksum=False) == b"unknown command\r\n"
    assert ask(dev, "c 0", with_checksum=False) == b"invalid command format\r\n"
    assert dev.handle_line(b"r axis0.current_state *12", 0.0) is None  # bad checksum: silence
    assert dev.counts["bad_checksum"] == 1
    # the encoders: %f of motor turns p/lead and of body turns z/0.2048 (0.70 m drop)
    pos, vel = (float(v) for v in ask(dev, "f 1", with_checksum=False).split())
    assert pos == pytest.approx(0.70 / 0.2048, abs=1 / 8192) and vel == 0.0


def test_torque_acts_only_in_closed_loop_and_the_body_is_held_until_then():
    dev = Device(PRM)
    ask(dev, "c 0 1.0", 0.0)
    dev.advance(0.5)
    assert dev.sim.t == 0.0 and dev.torque_output() == 0.0  # idle: held, no torque
    dev = armed_device()
    ask(dev, "c 0 1.0", 0.0)
    dev.advance(0.05)
    # the loop closed on the state machine's first poll, at 1 ms: the model ran from there
    assert dev.torque_output() == 1.0 and dev.sim.t == pytest.approx(0.049)
    assert dev.sim.state.z < 0.70  # let go: falling


def test_a_reading_is_of_the_state_when_its_line_is_handled_and_a_torque_acts_from_its_line():
    dev = armed_device()
    ask(dev, "c 0 0.5", 0.0123)  # between two whole milliseconds
    t1 = dev.sim.t
    assert dev.t_phys == 0.0123 and dev.torque_output() == 0.5
    ask(dev, "u 0", 0.0126)
    pos, _ = (float(v) for v in ask(dev, "f 1", 0.01287, with_checksum=False).split())
    assert dev.sim.t - t1 == pytest.approx(0.00057, abs=1e-12)  # the model is where the line is
    assert pos == pytest.approx(dev.sim.state.z / 0.2048, abs=1 / 8192)


def test_an_enabled_watchdog_that_nothing_feeds_latches_its_error_in_idle():
    # main.cpp:410-420 checks every axis each control tick, in any state; the boot feed
    # (axis.cpp:80) ran with the default timeout 0, so an enabled, never fed counter is empty
    dev = Device(PRM)
    ask(dev, "w axis0.config.watchdog_timeout 0.1", 0.0)
    ask(dev, "w axis0.config.enable_watchdog 1", 0.0)
    dev.advance(0.01)
    a = dev.axes[0]
    assert a.current_state == oa.AXIS_STATE_IDLE
    assert a.error == oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    # f, r, w and sc do not feed (ascii_protocol.cpp:275, 345, 367, 330); u and c do (:391, :207)
    ask(dev, "u 0", 0.02)  # feed first: cleared on an empty counter, it latches again
    ask(dev, "sc", 0.02)
    for k in range(1, 15):  # 10 ms apart, to 0.16 s: only reads and writes
        t = 0.02 + 0.01 * k
        ask(dev, "f 0", t)
        ask(dev, "r axis0.error", t)
        ask(dev, "w axis0.motor.config.torque_lim 1.5", t)
        assert bool(a.error) == (t > 0.12 + 1e-9), t  # the feed at 0.02 lasted 0.1 s
    ask(dev, "u 0", 0.2)
    ask(dev, "sc", 0.2)
    for k in range(20):
        ask(dev, "c 0 0" if k % 2 else "u 0", 0.2 + 0.05 * k)  # fed every 50 ms
    assert a.error == 0


def test_a_requested_state_is_taken_up_on_the_state_machines_next_poll():
    # axis.cpp:447-450 (the idle loop polls every 1 ms), :485 (the request reads 0 once taken)
    dev = Device(PRM)
    ask(dev, "u 0", 0.0)
    ask(dev, "w axis0.requested_state 8", 0.0004)
    assert ask(dev, "r axis0.current_state", 0.0005, False) == b"1\r\n"
    assert ask(dev, "r axis0.requested_state", 0.0005, False) == b"8\r\n"
    assert ask(dev, "r axis0.current_state", 0.0011, False) == b"8\r\n"
    assert ask(dev, "r axis0.requested_state", 0.0011, False) == b"0\r\n"


def test_a_latched_error_drops_closed_loop_to_idle_without_invalid_state():
    # the state is entered and its checks fail on the next tick (main.cpp:417-419); only an
    # uncalibrated board is refused with INVALID_STATE (axis.cpp:575, :588)
    dev = Device(PRM)
    ask(dev, "w axis0.config.watchdog_timeout 0.1", 0.0)
    ask(dev, "w axis0.config.enable_watchdog 1", 0.0)  # never fed: expired
    ask(dev, "w axis0.requested_state 8", 0.001)
    dev.advance(0.003)
    assert dev.axes[0].current_state == oa.AXIS_STATE_IDLE
    assert dev.axes[0].error == oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    raw = Device(PRM, DeviceConfig(calibrated=False))
    ask(raw, "w axis0.requested_state 8", 0.0)
    raw.advance(0.002)
    assert raw.axes[0].current_state == oa.AXIS_STATE_IDLE
    assert raw.axes[0].error == oa.AXIS_ERROR_INVALID_STATE
    assert ask(raw, "r axis0.motor.is_calibrated", 0.002, False) == b"0\r\n"
    ask(raw, "w axis0.requested_state 1", 0.002)  # taking a request clears it (axis.cpp:487)
    raw.advance(0.004)
    assert raw.axes[0].error == 0


def test_the_board_reports_its_firmware_version():
    dev = Device(PRM)
    assert [ask(dev, f"r fw_version_{k}", 0.0, False) for k in ("major", "minor", "revision")
            ] == [b"0\r\n", b"5\r\n", b"6\r\n"]


def test_watchdog_expiry_sets_its_error_and_idles_the_axis():
    dev = armed_device()
    for k in range(5):  # fed every 20 ms: stays armed
        ask(dev, "u 0", 0.02 * k)
    dev.advance(0.09)
    assert ask(dev, "r axis0.current_state", 0.09, False) == b"8\r\n"
    dev.advance(0.25)
    assert ask(dev, "r axis0.current_state", 0.25, False) == b"1\r\n"
    assert int(ask(dev, "r axis0.error", 0.25, False)) == oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    # closed loop does not hold while the error stands; fed, then cleared, it does
    ask(dev, "w axis0.requested_state 8", 0.26)
    assert ask(dev, "r axis0.current_state", 0.262, False) == b"1\r\n"
    ask(dev, "u 0", 0.27)
    ask(dev, "sc", 0.27)
    ask(dev, "w axis0.requested_state 8", 0.27)
    assert ask(dev, "r axis0.current_state", 0.272, False) == b"8\r\n"


def test_nan_torque_disarms_with_an_error():
    dev = armed_device()
    ask(dev, "c 0 nan", 0.01)
    assert dev.torque_output() == 0.0
    assert ask(dev, "r axis0.current_state", 0.01, False) == b"1\r\n"
    assert int(ask(dev, "r axis0.error", 0.01, False)) & oa.AXIS_ERROR_CONTROLLER_FAILED


def test_torque_limit_property_caps_the_output():
    dev = armed_device()
    ask(dev, "w axis0.motor.config.torque_lim 0.5", 0.0)
    ask(dev, "c 0 1.5", 0.0)
    assert dev.torque_output() == 0.5
    assert ask(dev, "r axis0.motor.config.torque_lim", 0.0, False) == b"0.500000\r\n"
    assert ask(dev, "w axis0.current_state 8", 0.0, False) == b"not implemented\r\n"


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_stall_of_the_emulator_inside_a_batch_of_lines_is_not_blamed_on_the_driver():
    """The emulator read ``f 0`` and ``f 1`` in one batch and the host did not run it for
    124 ms between the two (seen under load): the driver's zero-torque feed was
    waiting in the pty all that time, so the device's watchdog must not expire. A driver that
    really stops feeding still trips it, through the same clock."""
    from hopper_hw.emulator import DeviceClock

    fake = FakeClock()
    dev = armed_device()
    clock = DeviceClock(dev, fake)
    ask(dev, "c 0 0", clock.now())
    for _ in range(50):  # the serving loop turns every 0.5 ms, the driver feeds every 1 ms
        fake.t += 0.0005
        dev.advance(clock.now())
        if round((fake.t - 100.0) / 0.0005) % 2 == 0:
            ask(dev, "c 0 0", clock.now())
    ask(dev, "f 0", clock.now())
    fake.t += 0.124  # the stall, between two lines of one batch
    ask(dev, "f 1", clock.now())
    ask(dev, "c 0 0", clock.now())  # the feed that was waiting behind it
    assert ask(dev, "r axis0.current_state", clock.now(), False) == b"8\r\n"
    assert dev.counts["watchdog_expired"] == 0
    # the stall is counted, once, with its length; the 0.5 ms turns are not
    assert (dev.counts["loop_stalls"], dev.counts["loop_stalled_ms"]) == (1, 124)
    for _ in range(300):  # now the driver is gone: the loop keeps turning, nobody feeds
        fake.t += 0.0005
        dev.advance(clock.now())
    assert ask(dev, "r axis0.current_state", clock.now(), False) == b"1\r\n"
    assert int(ask(dev, "r axis0.error", clock.now(), False)) == \
        oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED


def test_the_added_latency_is_not_excused():
    """``--latency`` models the link: requests reach the device late, and its watchdog sees
    them late (resume() takes the gap without excusing it)."""
    from hopper_hw.emulator import DeviceClock

    fake = FakeClock()
    dev = armed_device()
    clock = DeviceClock(dev, fake)
    ask(dev, "c 0 0", clock.now())
    fake.t += 0.15  # a reply waited 150 ms on the link
    clock.resume()
    dev.advance(clock.now())
    assert dev.counts["watchdog_expired"] == 1


def test_faults_from_armed_count_from_the_first_closed_loop_and_not_before():
    """``--faults-from armed``: no fault is due while the board has not been armed, however
    late; from the first closed loop on, T counts from it, and an axis that falls back to
    idle (its watchdog) does not start it again."""
    from hopper_hw.emulator import FaultClock, due

    dev = Device(PRM)
    faults = FaultClock(dev, armed=True)
    assert faults.since(50.0) is None and not due(2.0, faults.since(50.0))
    ask(dev, "w axis0.requested_state 8", 60.0)
    dev.advance(60.002)
    assert faults.since(60.002) == 0.0
    assert not due(2.0, faults.since(61.9)) and due(2.0, faults.since(62.002))
    dev.advance(61.0)  # nobody feeds it, but no watchdog is on: it is still in closed loop
    dev.axes[0].current_state = oa.AXIS_STATE_IDLE
    assert due(2.0, faults.since(62.1))
    assert not due(None, faults.since(100.0))  # a fault not asked for is never due
    start = FaultClock(Device(PRM), armed=False)  # the default: from the emulator's start
    assert due(2.5, start.since(2.5)) and not due(2.5, start.since(2.4))


def test_a_read_is_cut_to_nine_characters_without_notice():
    # the value is printed into a 10-byte buffer (ascii_protocol.cpp:356-358) with snprintf
    # (fibre-cpp/protocol.hpp:183-192)
    dev = Device(PRM)
    ask(dev, "w axis0.motor.config.torque_lim 123.456789", 0.0)
    assert ask(dev, "r axis0.motor.config.torque_lim", 0.0, False) == b"123.45678\r\n"
    dev.axes[0].motor_error = 12_345_678_901
    assert ask(dev, "r axis0.motor.error", 0.0, False) == b"123456789\r\n"
    assert ask(dev, "r axis0.nope", 0.0, False) == b"invalid property\r\n"  # not cut


def test_an_empty_line_is_an_unknown_command_and_the_system_commands_are_silent():
    # '\r', '\n' and '!' each end a line (ascii_protocol.cpp:417-428); an empty one falls to
    # the default case (:125); ss, se and sr answer nothing (:330-339)
    dev = Device(PRM)
    assert dev.handle_line(b"", 0.0) == b"unknown command\r\n"
    for cmd in ("ss", "se", "sr", "sc"):
        assert ask(dev, cmd, 0.0) is None


def test_the_shipped_velocity_limit_caps_torque_near_it_and_trips_overspeed():
    # vel_limit 2 turn/s, tolerance 1.2, vel_gain 1/6 (controller.hpp:28-32); the torque-mode
    # limit (controller.cpp:388-394, limitVel at :137-142); overspeed (:331-339)
    dev = armed_device()
    ask(dev, "w axis0.controller.config.vel_limit 2.0", 0.002)
    ask(dev, "c 0 1.5", 0.002)
    assert dev.torque_output() == pytest.approx(2.0 / 6.0)  # at rest: (2 - 0) / 6 Nm
    fastest = 0.0
    for k in range(1, 200):  # fed, and never faster than the limit
        ask(dev, "u 0", 0.002 + 0.001 * k)
        fastest = max(fastest, abs(dev.motor_velocity()))
    a = dev.axes[0]
    assert 0.1 < fastest <= 2.0 * 1.01 and a.controller_error == 0
    fast = armed_device()
    ask(fast, "w axis0.controller.config.enable_torque_mode_vel_limit 0", 0.002)
    ask(fast, "w axis0.controller.config.vel_limit 2.0", 0.002)
    ask(fast, "c 0 1.5", 0.002)  # no torque cap: it speeds past 2.4 turn/s
    for k in range(1, 100):
        ask(fast, "u 0", 0.002 + 0.001 * k)
    b = fast.axes[0]
    assert b.controller_error == oa.CONTROLLER_ERROR_OVERSPEED
    assert b.error & oa.AXIS_ERROR_CONTROLLER_FAILED and b.current_state == oa.AXIS_STATE_IDLE


# -- firmware 0.6.11 ---------------------------------------------------------------------------

def board06(**cfg):
    return Device(PRM, DeviceConfig(firmware=(0, 6, 11), **cfg))


def test_06_reports_active_errors_and_disarm_reason_not_the_legacy_fields():
    """0.6 moved the errors to axis0.active_errors / disarm_reason / procedure_result, the
    watchdog's bit is 0x01000000 (odrive 0.6.11 enums.py, utils.py:146-151)."""
    dev = board06()
    assert ask(dev, "r axis0.error") == b"invalid property*%d\r\n" % oa.checksum(
        b"invalid property")
    for cmd in ("w axis0.config.watchdog_timeout 0.1", "u 0", "w axis0.config.enable_watchdog 1",
                "w axis0.requested_state 8"):
        assert ask(dev, cmd) is None
    dev.advance(0.002)
    assert ask(dev, "r axis0.procedure_result", 0.002).startswith(b"1*")  # BUSY
    dev.advance(0.2)  # nobody feeds it
    assert ask(dev, "r axis0.active_errors", 0.2).startswith(b"16777216*")
    assert ask(dev, "r axis0.disarm_reason", 0.2).startswith(b"16777216*")
    assert ask(dev, "r axis0.procedure_result", 0.2).startswith(b"3*")  # DISARMED
    assert ask(dev, "r axis0.current_state", 0.2).startswith(b"1*")
    assert ask(dev, "sc", 0.2) is None
    assert ask(dev, "r axis0.active_errors", 0.2).startswith(b"0*")


def test_06_ships_10_turns_per_second_and_limits_torque_by_the_current_limit():
    dev = board06()
    a = dev.axes[0]
    assert ask(dev, "r axis0.controller.config.vel_limit").startswith(b"10.000000*")
    for cmd in ("w axis0.controller.config.vel_limit 58", "u 0",
                "w axis0.config.motor.current_soft_max 20", "w axis0.requested_state 8"):
        assert ask(dev, cmd) is None
    dev.advance(0.002)
    ask(dev, "c 0 1.5", 0.002)
    assert dev.torque_output() == pytest.approx(20 * a.torque_constant)  # 1.0 Nm


def test_06_says_not_calibrated_in_procedure_result():
    dev = board06(calibrated=False)
    assert ask(dev, "r axis0.motor.is_calibrated") .startswith(b"invalid property")
    ask(dev, "w axis0.requested_state 8")
    dev.advance(0.002)
    assert ask(dev, "r axis0.procedure_result", 0.002).startswith(b"14*")  # NOT_CALIBRATED
    assert ask(dev, "r axis0.active_errors", 0.002).startswith(b"0*")
    assert dev.axes[0].current_state == oa.AXIS_STATE_IDLE


@pytest.mark.parametrize("firmware,replies", [("0.5.6", 2), ("0.6.11", 1)])
def test_06_discards_a_reply_made_while_the_previous_one_is_sent(tmp_path, firmware, replies):
    """Two requests in one write: 0.5.6 answers both; 0.6 drops the second reply, made while
    the first was still going out."""
    import subprocess
    import sys
    import time

    import serial

    link = tmp_path / "odrive"
    proc = subprocess.Popen([sys.executable, "-m", "hopper_hw.emulator", "--link", str(link),
                             "--firmware", firmware], stdout=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 60
        while not link.exists() and time.monotonic() < end:
            time.sleep(0.05)
        port = serial.Serial(str(link), timeout=0.5)
        port.write(oa.frame("r fw_version_minor") + oa.frame("r fw_version_revision"))
        lines = [port.readline() for _ in range(2)]
        port.write(oa.frame("r fw_version_major"))  # one request at a time: answered
        lines.append(port.readline())
        port.close()
    finally:
        proc.terminate()
        proc.wait(10)
    got = [ln for ln in lines[:2] if ln]
    assert len(got) == replies, got
    assert got[0].startswith(firmware.split(".")[1].encode())
    assert lines[2].startswith(b"0*")


@pytest.mark.parametrize("cmd", ["p 0 1.5", "q 0 1.5 3 0.5", "v 0 2", "t 0 4", "esl 0 100"])
def test_every_setpoint_command_feeds_the_watchdog(cmd):
    """p (ascii_protocol.cpp:151), q (:177), v (:199), t (:267) and esl (:241) feed it, as c
    and u do: an enabled watchdog fed by any of them every 50 ms does not expire."""
    dev = Device(PRM)
    for c in ("w axis0.config.watchdog_timeout 0.1", "u 0", "w axis0.config.enable_watchdog 1"):
        ask(dev, c)
    for k in range(1, 40):
        reply = ask(dev, cmd, 0.05 * k)
    assert dev.axes[0].error == 0
    if cmd.startswith("esl"):  # answered, as the firmware does (:242)
        assert reply.startswith(b"encoder set to 100")
    else:
        assert reply is None
    dev.advance(2.2)  # then nothing: it expires
    assert dev.axes[0].error & oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
