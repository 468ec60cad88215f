"""CANSimple: the frames byte for byte, the emulated board's answers (each with its source), and
the driver against the board over python-can's in-process ``virtual`` bus."""

import itertools
import math
import struct
import threading
import time

import pytest

from hopper_hw import emulator
from hopper_hw import odrive_ascii as oa
from hopper_hw import odrive_can as ocan
from hopper_hw.device import Device, DeviceConfig
from hopper_hw.device_can import CanBoard, Frame, endpoint_ids
from hopper_hw.driver_core import DriverConfig, LegDriver
from hopper_hw.motor import open_controller
from hopper_sim.params import HopperParams

PRM = HopperParams()
V06 = (0, 6, 11)


def test_frames_byte_for_byte():
    # Set_Input_Torque 1.0 Nm to node 3: id 3 << 5 | 0x0E, a little-endian float
    assert ocan.arbitration_id(3, ocan.SET_INPUT_TORQUE) == 0x6E
    assert ocan.encode_torque(1.0)[:4] == bytes.fromhex("0000803f")
    with pytest.raises(ocan.CanProtocolError):
        ocan.encode_torque(float("nan"))
    # a heartbeat: active_errors WATCHDOG_TIMER_EXPIRED, closed loop, procedure BUSY
    hb = ocan.decode_heartbeat(bytes([0, 0, 0, 1, 8, 1, 0, 0]))
    assert hb == ocan.Heartbeat(ocan.ERROR_WATCHDOG_TIMER_EXPIRED, 8, ocan.PROCEDURE_BUSY, False)
    assert ocan.encode_heartbeat(hb) == bytes([0, 0, 0, 1, 8, 1, 0, 0])
    # RxSdo write of a float to endpoint 0x1234: opcode 1, id LE, reserved, value
    assert ocan.encode_sdo(ocan.SDO_WRITE, 0x1234, "float", 2.0) == \
        bytes([1, 0x34, 0x12, 0]) + struct.pack("<f", 2.0)
    assert ocan.split_id(0x6E) == (3, 0x0E)
    with pytest.raises(ocan.CanProtocolError, match="8 expected"):
        ocan.decode_heartbeat(b"\0\0\0")
    assert ocan.describe_errors(0x01008000) == "VELOCITY_LIMIT_VIOLATION | WATCHDOG_TIMER_EXPIRED"


def board(**cfg):
    dev = Device(PRM, DeviceConfig(firmware=V06, **cfg))
    return dev, CanBoard(dev, node_id=4)


def frame(node, cmd, data=b"", remote=False):
    return Frame(ocan.arbitration_id(node, cmd), data, remote)


def sdo_write(b, name, kind, value, now, node=4):
    ep = endpoint_ids()[name][0]
    return b.handle(frame(node, ocan.RX_SDO, ocan.encode_sdo(ocan.SDO_WRITE, ep, kind, value)),
                    now)


def test_every_frame_to_the_axis_feeds_its_watchdog():
    """can_simple.cpp:60 feeds before it looks at the command: a remote frame asking for the
    encoder estimates keeps the watchdog from expiring; frames to other nodes do not."""
    dev, b = board()
    sdo_write(b, "axis0.config.watchdog_timeout", "float", 0.1, 0.0)
    sdo_write(b, "axis0.config.enable_watchdog", "bool", True, 0.0)
    for k in range(1, 50):  # 2 s, a frame every 40 ms
        b.handle(frame(4, ocan.GET_ENCODER_ESTIMATES, remote=True), 0.04 * k)
        b.handle(frame(9, ocan.SET_INPUT_TORQUE, ocan.encode_torque(0.0)), 0.04 * k + 0.02)
    assert dev.axes[0].error == 0
    for k in range(1, 10):  # now only other nodes' frames: it expires
        b.handle(frame(9, ocan.SET_INPUT_TORQUE, ocan.encode_torque(0.0)), 2.0 + 0.04 * k)
    assert dev.axes[0].error & oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
    hb = ocan.decode_heartbeat(b.handle(frame(4, ocan.HEARTBEAT, remote=True), 2.5)[0].data)
    assert hb.active_errors == ocan.ERROR_WATCHDOG_TIMER_EXPIRED  # 0.6's bit (enums.py)


def test_requests_are_answered_and_the_cyclic_frames_keep_their_rates():
    dev, b = board()
    (v,) = b.handle(frame(4, ocan.GET_VERSION, remote=True), 0.0)
    assert v.arbitration_id == ocan.arbitration_id(4, ocan.GET_VERSION)
    assert ocan.decode_version(v.data) == V06
    # a frame without data asks too (can_simple.cpp:94: msg.rtr || msg.len == 0)
    (e,) = b.handle(frame(5, ocan.GET_ENCODER_ESTIMATES), 0.0)
    assert e.arbitration_id == ocan.arbitration_id(5, ocan.GET_ENCODER_ESTIMATES)
    z_turns = ocan.decode_two_floats(e.data, "x")[0]
    assert z_turns * DeviceConfig.body_m_per_turn == pytest.approx(DeviceConfig.drop_height,
                                                                   abs=1e-4)
    sent = []
    for k in range(1001):  # 1 s at 1 kHz: 10 ms estimates and 100 ms heartbeats per node
        sent += b.cyclic(k * 1e-3)
    count = {key: len(list(g)) for key, g in itertools.groupby(
        sorted(ocan.split_id(f.arbitration_id) for f in sent))}
    assert count[(4, ocan.GET_ENCODER_ESTIMATES)] == 101 and count[(4, ocan.HEARTBEAT)] == 11
    assert count[(5, ocan.GET_ENCODER_ESTIMATES)] == 101
    sdo_write(b, "axis0.config.can.encoder_msg_rate_ms", "uint32", 1, 1.0)
    fast = [f for k in range(1, 1001) for f in b.cyclic(1.0 + k * 1e-3)
            if ocan.split_id(f.arbitration_id) == (4, ocan.GET_ENCODER_ESTIMATES)]
    assert len(fast) == 1000


def test_set_limits_and_the_current_limit_cap_the_torque():
    dev, b = board()
    a = dev.axes[0]
    assert a.vel_limit == 10.0  # 0.6.1 and later ship 10 turn/s
    b.handle(frame(4, ocan.SET_LIMITS, ocan.encode_two_floats(58.0, 20.0)), 0.0)
    assert (a.vel_limit, a.current_lim) == (58.0, 20.0)
    b.handle(frame(4, ocan.SET_CONTROLLER_MODE, ocan.encode_u32s(1, 1)), 0.0)
    b.handle(frame(4, ocan.SET_AXIS_STATE, ocan.encode_u32s(8)), 0.0)
    b.handle(frame(4, ocan.SET_INPUT_TORQUE, ocan.encode_torque(1.5)), 0.002)
    assert a.current_state == oa.AXIS_STATE_CLOSED_LOOP_CONTROL
    assert dev.torque_output() == pytest.approx(20.0 * a.torque_constant)  # 1.0 Nm, not 1.5
    # an SDO read is answered by TxSdo with the endpoint and the value
    ep, _ = endpoint_ids()["axis0.controller.config.vel_limit"]
    (r,) = b.handle(frame(4, ocan.RX_SDO, ocan.encode_sdo(ocan.SDO_READ, ep, "float")), 0.003)
    assert ocan.split_id(r.arbitration_id) == (4, ocan.TX_SDO)
    _, got_ep, raw = ocan.decode_sdo(r.data)
    assert got_ep == ep and ocan.sdo_value(raw, "float") == 58.0
    assert b.handle(frame(4, ocan.RX_SDO, ocan.encode_sdo(ocan.SDO_READ, 7777, "float")),
                    0.004) == []  # no such endpoint: no answer


def test_an_uncalibrated_board_says_not_calibrated_in_procedure_result():
    dev, b = board(calibrated=False)
    b.handle(frame(4, ocan.SET_AXIS_STATE, ocan.encode_u32s(8)), 0.0)
    (f,) = b.handle(frame(4, ocan.HEARTBEAT, remote=True), 0.002)
    hb = ocan.decode_heartbeat(f.data)
    assert hb.axis_state == oa.AXIS_STATE_IDLE
    assert hb.procedure_result == ocan.PROCEDURE_NOT_CALIBRATED and hb.active_errors == 0


def test_cansimple_needs_the_06_board():
    with pytest.raises(ValueError, match="0.6.11"):
        CanBoard(Device(PRM), 0)


# -- the driver on a virtual bus -------------------------------------------------------------

_channels = itertools.count()


class Served:
    """The emulator's CAN loop in a thread on a fresh virtual channel."""

    def __init__(self, tmp_path, *flags):
        self.channel = f"hopper-test-{next(_channels)}"
        self.endpoints = str(tmp_path / "flat_endpoints.json")
        self.args = emulator.parse_args(["--can-interface", "virtual", "--can-channel",
                                         self.channel, "--endpoints", self.endpoints, *flags])
        self.stop: list[int] = []
        self.boards: list[CanBoard] = []
        self.thread = threading.Thread(target=emulator.serve_can,
                                       args=(self.args, self.stop, self.boards), daemon=True)
        self.thread.start()
        end = time.monotonic() + 60
        while not (tmp_path / "flat_endpoints.json").exists() and time.monotonic() < end:
            time.sleep(0.01)

    def driver(self, **cfg):
        dev = open_controller("odrive", "", 0, 0.01, "virtual", self.channel, 0, self.endpoints)
        drv = LegDriver(dev, PRM, DriverConfig(**cfg))
        drv.writers(True, False, "/controller is the only publisher")
        return drv

    def close(self):
        self.stop.append(1)
        self.thread.join(5)


@pytest.fixture
def served(tmp_path):
    made = []

    def make(*flags):
        d = tmp_path / str(len(made))
        d.mkdir()
        made.append(Served(d, *flags))
        return made[-1]
    yield make
    for s in made:
        s.close()


def run(drv, seconds, torque=None, until=None):
    """Tick the driver in real time for ``seconds``; command ``torque(sample)`` when armed."""
    end = time.monotonic() + seconds
    samples = []
    while time.monotonic() < end:
        now = time.monotonic()
        s = drv.tick(now)
        if s is not None:
            samples.append(s)
            if torque is not None and drv.armed:
                drv.command(torque(s), 0.0, now)
        if until is not None and until():
            break
        time.sleep(0.0003)
    return samples


# the board's thread and the driver share this interpreter on wall-clock time: with the
# suite's other processes and two busy loops beside them it went a second without sending
@pytest.mark.realtime
def test_the_driver_configures_arms_and_commands_over_can(served):
    srv = served()
    # a 1 s watchdog: the board's thread here shares the interpreter with the driver, and on a
    # loaded host one can hold it for longer than the default 100 ms (the graph tests run the
    # board in a process of its own, on the default)
    drv = srv.driver(watchdog_timeout=1.0)
    assert run(drv, 2.0, until=lambda: drv.connected) is not None and drv.connected
    assert drv.state_name() == "disarmed", drv.notices
    motor, body = srv.boards[0].device.axes
    # configured as the motion needs, each read back: torque control, the velocity limit from
    # the no-load speed, the torque limit as a current limit, the estimates every millisecond
    # on both nodes, the watchdog's timeout with the watchdog left disabled
    assert motor.control_mode == oa.CONTROL_MODE_TORQUE_CONTROL
    assert motor.vel_limit == pytest.approx(drv.velocity_limit(), rel=1e-6)
    assert motor.current_lim * motor.torque_constant == pytest.approx(1.78, rel=1e-6)
    assert motor.enable_torque_mode_vel_limit and motor.enable_overspeed_error
    assert motor.encoder_msg_rate_ms == body.encoder_msg_rate_ms == 1
    assert motor.watchdog_timeout == pytest.approx(1.0) and not motor.enable_watchdog
    drv.arm("test", time.monotonic())
    assert motor.enable_watchdog
    samples = run(drv, 1.5, torque=lambda s: 0.4 if s.p < 0.03 else 0.0)
    assert drv.state_name() == "armed", drv.notices
    # the encoder estimates every millisecond: about one sample per 1 ms of ticking (1,500 on
    # a quiet machine; a loaded one starves the board's thread here)
    assert len(samples) > 300, len(samples)
    assert max(s.p for s in samples) > 0.01  # the nut moved under the torque sent
    # (the host-side command timeout is not checked here: the board's thread in this process
    # can hold the interpreter for over 20 ms, and the driver then rightly sends zero torque)


def test_an_uncalibrated_board_is_refused_over_can_with_the_reason(served):
    srv = served("--uncalibrated")
    drv = srv.driver()
    run(drv, 2.0, until=lambda: drv.connected)
    with pytest.raises(oa.ProtocolError, match="not calibrated"):
        drv.arm("test", time.monotonic())
    assert drv.state_name() == "disarmed"


def test_a_silent_board_is_a_lost_link_and_its_watchdog_idles_the_motor(served):
    srv = served("--silent-at", "0.5", "--faults-from", "armed")
    drv = srv.driver(watchdog_timeout=0.3)  # (a margin for a loaded host: see above)
    run(drv, 2.0, until=lambda: drv.connected)
    drv.arm("test", time.monotonic())
    run(drv, 3.0, torque=lambda s: 0.1, until=lambda: drv.counts["link_lost"] > 0)
    assert drv.counts["link_lost"] == 1 and not drv.armed, drv.notices
    a = srv.boards[0].device.axes[0]
    end = time.monotonic() + 5.0  # nothing feeds it now (the board's own stalls are excused)
    while a.current_state != oa.AXIS_STATE_IDLE and time.monotonic() < end:
        time.sleep(0.01)
    assert a.current_state == oa.AXIS_STATE_IDLE
    assert a.error & oa.AXIS_ERROR_WATCHDOG_TIMER_EXPIRED


def test_an_unsupported_firmware_is_refused_over_can_with_the_version_it_speaks(served):
    srv = served()
    srv.boards[0].device.config.firmware = (0, 6, 10)  # the board says 0.6.10
    drv = srv.driver()
    run(drv, 1.0, until=lambda: any("not supported" in t for _, t in drv.notices))
    assert drv.state_name() == "disconnected"
    assert any("firmware 0.6.10 is not supported" in t and "0.6.11" in t
               for _, t in drv.notices), drv.notices


def test_an_idle_disarmed_driver_on_can_latches_no_watchdog_error(served):
    """Configured with the shortest watchdog (10 ms) and left idle and disarmed for 3 s (300
    timeouts): the watchdog is not enabled while nothing feeds it, so nothing latches. (Not
    armed here: on a 10 ms watchdog the board's thread in this process, which shares the
    interpreter with the driver, can itself be late by that much.)"""
    srv = served()
    drv = srv.driver(watchdog_timeout=0.01)
    samples = run(drv, 3.0)
    a = srv.boards[0].device.axes[0]
    assert drv.state_name() == "disarmed" and a.error == 0 and drv.device_errors == {}
    assert a.watchdog_timeout == pytest.approx(0.01) and not a.enable_watchdog
    assert len(samples) > 500  # it went on sampling all along


def test_lost_frames_are_lived_through(served):
    """2 % of the frames lost either way: the driver connects (retrying a read-back whose
    answer was lost), arms (retried as an operator would), and stays armed; the lost cycles
    are counted, and no command is taken from a stale estimate."""
    srv = served("--drop", "0.02")
    drv = srv.driver(watchdog_timeout=1.0)  # (a margin for a loaded host: see above)
    run(drv, 10.0, until=lambda: drv.connected)
    assert drv.connected, drv.notices
    for _ in range(10):
        try:
            drv.arm("test", time.monotonic())
            break
        except oa.ProtocolError:
            run(drv, 0.2)
    assert drv.state_name() == "armed", drv.notices
    # 2,000 samples read (2 s on a quiet machine; the board's thread shares this interpreter,
    # and on a starved host it stalled 3.1 s in 2 s), armed all along
    samples: list = []
    give_up = time.monotonic() + 30.0
    while len(samples) < 2000 and time.monotonic() < give_up:
        samples += run(drv, 0.25, torque=lambda s: 0.0)
        assert drv.state_name() == "armed", drv.notices
    assert len(samples) >= 2000, f"{len(samples)} samples in 30 s"
    b = srv.boards[0].counts
    assert b["frames_dropped"] > 10 and b["frames_unsent"] > 10, b  # it did lose frames


@pytest.mark.realtime  # as above: the board's thread must run while the driver is late
def test_after_a_late_driver_every_device_cycle_is_still_read_in_order(served):
    """The board's cycles are queued: a driver that did not read for 6 ms (or until three were
    queued) then reads each of them, oldest first, none skipped. (Their spacing is not
    checked: the board's thread here shares the interpreter with the test and sends in
    bursts.)"""
    srv = served()
    drv = srv.driver()
    run(drv, 2.0, until=lambda: drv.connected)
    dev = drv.device
    while dev.read() is not None:  # up to now
        pass
    skipped = dev.counts["estimates_skipped"]
    start = time.monotonic()
    time.sleep(0.006)
    # a loaded host may not have run the board's thread meanwhile (seen under load: not one
    # cycle in the 6 ms, the board's loop stalled 640 ms in all): late for as long as it takes
    # the board to queue three
    while dev.pending() < 3 and time.monotonic() < start + 2.0:
        time.sleep(0.001)
    stamps = []
    while dev.pending():
        r = dev.read()
        assert r is not None
        stamps.append(r.stamp_ns)
    held = time.monotonic() - start
    assert len(stamps) >= 3, stamps
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # in order, each once
    # none skipped but a cycle that waited past STALE_ESTIMATE: where a loaded host held this
    # thread longer than that (beside two busy loops: 2 skipped), one per millisecond beyond
    late = max(0.0, held - dev.STALE_ESTIMATE)
    assert dev.counts["estimates_skipped"] - skipped <= 1 + math.ceil(late / 0.001), held


def test_estimates_are_paired_by_their_receive_times_and_a_lost_one_shifts_no_cycle():
    """A frame carries no cycle count: the motor's and the body's estimates of a cycle are
    paired by their kernel receive times. With cycle 3's motor estimate lost, every later
    cycle still joins the two of the same cycle (paired by arrival alone, each would take
    the body's of the cycle before, a millisecond of motion off, until another loss); a body
    estimate that came 0.2 ms before the motor's is carried to it with its velocity."""
    import can

    from hopper_hw.motor_can import CanLink, ODriveCan

    link = CanLink("virtual", "unused", 0)
    dev = ODriveCan(link, "")
    t0 = 1.8e9

    def frame(node, cmd, data, at):
        link._on_frame(can.Message(arbitration_id=ocan.arbitration_id(node, cmd), data=data,
                                   is_extended_id=False, timestamp=at))

    def estimate(node, pos, vel, at):
        frame(node, ocan.GET_ENCODER_ESTIMATES, ocan.encode_two_floats(pos, vel), at)

    for k in range(7):
        at = t0 + k * 1e-3
        if k != 3:
            estimate(0, float(k), 0.0, at)
        estimate(1, float(k), 0.0, at + 20e-6)
    pairs = [(ocan.decode_two_floats(c[0], "m")[0], ocan.decode_two_floats(c[1], "b")[0])
             for c in link.cycles]
    assert pairs == [(k, k) for k in (0, 1, 2, 4, 5, 6)], pairs
    assert link.unpaired == 1
    # the body's estimate first, 0.2 ms before the motor's, moving at 2 turn/s
    frame(0, ocan.HEARTBEAT, ocan.encode_heartbeat(ocan.Heartbeat(0, 8, 0, False)), t0)
    link.cycles.clear()
    estimate(1, 10.0, 2.0, t0 + 0.0100)
    estimate(0, 10.0, 0.0, t0 + 0.0102)
    r = dev.read()
    assert r is not None and r.stamp_ns == int((t0 + 0.0102) * 1e9)
    assert r.body_turns == pytest.approx(10.0 + 2.0 * 0.0002, abs=1e-5)


def test_estimates_are_made_at_their_ticks_and_are_of_the_moment_they_leave():
    """A cyclic estimate due at a tick is made with the model at that tick, however late the
    loop comes to it (a torque frame that came after the tick then acts from its own time);
    with ``leave`` (when the frame will be on the wire) its position is carried there with
    its velocity, so that a driver that stamps it with its receive time has it right."""
    dev, b = board()
    for node in (4, 5):
        sdo_write(b, "axis0.config.can.encoder_msg_rate_ms", "uint32", 1, 0.0, node=node)
    b.cyclic(0.0)  # the grid's phase: ticks on whole milliseconds from here
    dev.held = False  # the body let go: it falls
    b.cyclic(0.0996)
    frames = b.cyclic(0.1006)  # 0.6 ms late for the tick at 0.100
    assert dev.t_phys == pytest.approx(0.100, abs=1e-12)
    assert sorted(ocan.split_id(f.arbitration_id)[0] for f in frames
                  if ocan.split_id(f.arbitration_id)[1] == ocan.GET_ENCODER_ESTIMATES) == [4, 5]
    # the model carried on to a leave time 80 us after the tick: 80 us of the body's fall
    b.leave = lambda i: dev.t_phys + 8e-5
    (f,) = [f for f in b.cyclic(0.101) if f.arbitration_id == ocan.arbitration_id(
        5, ocan.GET_ENCODER_ESTIMATES)]
    z_turns, v_turns = ocan.decode_two_floats(f.data, "x")
    x = dev.sim.state
    scale = DeviceConfig.body_m_per_turn
    assert v_turns * scale == pytest.approx(x.zdot, rel=1e-6) and x.zdot < -0.3
    cpr = DeviceConfig.counts_per_rev
    assert z_turns == pytest.approx((x.z + x.zdot * 8e-5) / scale, abs=1.0 / cpr)
    assert abs(z_turns - x.z / scale) > 0.5 * abs(x.zdot * 8e-5 / scale)
