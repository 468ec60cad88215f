"""``./hopper emulate``: an emulated ODrive on a pseudo-terminal, the plant model behind it.

Prints the pty's path (and keeps ``--link`` pointing at it), then serves the ODrive ASCII
subset of :mod:`hopper_hw.device` in real time until Ctrl-C. Faults, for testing the driver:
``--drop P`` (a reply is lost with probability P), ``--corrupt P`` (a reply's checksum is
wrong), ``--latency S`` (every reply waits S seconds), ``--unplug-at T`` and ``--replug-after S``
(the pty disappears at T seconds and, if asked, a new one appears S seconds later behind the
same ``--link``; the device itself stays powered, so its watchdog goes on running).

``--firmware 0.6.11`` emulates the 0.6 line (:mod:`hopper_hw.device`); over ASCII it also
discards a reply produced while the previous one is still being sent: a reply to a request that
came in the same read from the port as an earlier request that was answered.

``--can-interface udp_multicast`` (or ``socketcan`` with ``--can-channel can0`` on a Linux CAN
bus, ``virtual`` in one process) serves CANSimple instead of the pty, the same firmware model
behind it (:mod:`hopper_hw.device_can`; firmware 0.6.11). Axis 0 is ``--node-id``, the body
encoder ``--node-id`` + 1; ``--endpoints FILE`` writes the board's ``flat_endpoints.json``. CAN
faults: ``--drop P`` (a frame, either way, is lost with probability P), ``--silent-at T`` (from
T the board sends nothing, but still takes commands), ``--bus-off-at T`` and ``--bus-off-for S``
(the board's CAN controller is off the bus, neither sending nor receiving, for S seconds or for
good; its watchdog goes on running).

The fault times T count from the emulator's start, or with ``--faults-from armed`` from the
moment axis 0 first enters closed-loop control: "unplug 2 s into the hopping", however long the
driver took to connect and arm.
"""

from __future__ import annotations

import argparse
import collections
import os
import random
import select
import signal
import statistics
import sys
import threading
import time
import tty
from pathlib import Path

from hopper_hw import odrive_ascii as oa
from hopper_hw.device import Device, DeviceConfig

DEFAULT_GROUP = "239.74.163.2"  # python-can's udp_multicast IPv4 group
STALL = 0.01  # s: a gap between two turns of the serving loop longer than this is a stall
TO_WIRE_BLOCK = 100  # estimates whose echoes correct the time a frame takes to the wire


class DeviceClock:
    """The device's wall time [s since start], with the emulator's own stalls excused.

    A device's MCU never stalls, but this process can: the host may not run it for a while,
    and catching the physics up takes time. Every reading of the clock that comes more than
    ``STALL`` after the previous one hands the gap to :meth:`Device.excuse`, so that requests
    that waited in the pty are not late for the watchdog. Reading it between every two request
    lines matters: a stall in the middle of a batch of lines is a stall too (the driver's next
    ``c 0`` was waiting behind it). ``resume()`` takes a gap that the device is meant to live
    through (``--latency``) without excusing it."""

    def __init__(self, device: Device, clock=time.monotonic) -> None:
        self.device, self._clock = device, clock
        self.start = clock()
        self.last = 0.0

    def now(self) -> float:
        t = self._clock() - self.start
        if t - self.last > STALL:
            self.device.excuse(t - self.last)
        self.last = t
        return t

    def resume(self) -> float:
        self.last = self._clock() - self.start
        return self.last


class FaultClock:
    """The time the fault options' T count from (:func:`parse_args`: ``--faults-from``): the
    emulator's start, or the moment axis 0 first entered closed-loop control, before which
    ``since`` is None and no fault is due."""

    def __init__(self, device: Device, armed: bool) -> None:
        self.device, self.armed = device, armed
        self.t0: float | None = None if armed else 0.0

    def since(self, now: float) -> float | None:
        if self.t0 is None:
            if self.device.axes[0].current_state != oa.AXIS_STATE_CLOSED_LOOP_CONTROL:
                return None
            self.t0 = now
        return now - self.t0


def due(at: float | None, since: float | None) -> bool:
    """Whether a fault set for ``at`` (None: not asked for) is due ``since`` its clock's zero."""
    return at is not None and since is not None and since >= at


class Pty:
    """A pseudo-terminal pair in raw mode: the device holds the master end."""

    def __init__(self, link: Path | None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes as the device sends them
        self.path = os.ttyname(self.slave)
        self.link = link
        if link is not None:
            tmp = link.with_name(link.name + ".new")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.path)
            tmp.replace(link)  # atomic: a reader never sees the link missing

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="hopper emulate", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", help="parameter YAML of the robot, its plant section "
                    "(default: Table 1)")
    ap.add_argument("--link", help="keep this symlink pointing at the pty (a stable --port)")
    ap.add_argument("--drop", type=float, default=0.0, help="probability a reply is lost")
    ap.add_argument("--corrupt", type=float, default=0.0,
                    help="probability a reply's checksum is corrupted")
    ap.add_argument("--latency", type=float, default=0.0, help="added reply latency [s]")
    ap.add_argument("--unplug-at", type=float, default=None, help="close the pty at T [s]")
    ap.add_argument("--replug-after", type=float, default=None,
                    help="after an unplug, open a new pty S seconds later")
    ap.add_argument("--firmware", default="0.5.6",
                    help="the firmware the board reports and models: 0.5.6 or 0.6.11")
    ap.add_argument("--can-interface", default="",
                    help="serve CANSimple on this python-can interface (udp_multicast, "
                    "socketcan, virtual) instead of ASCII on a pty")
    ap.add_argument("--can-channel", default="",
                    help="the CAN channel (udp_multicast: a multicast group, default "
                    f"{DEFAULT_GROUP}; socketcan: can0)")
    ap.add_argument("--node-id", type=int, default=0,
                    help="CAN node id of axis 0 (the body encoder is node id + 1)")
    ap.add_argument("--endpoints", help="CAN: write the board's flat_endpoints.json here")
    ap.add_argument("--silent-at", type=float, default=None,
                    help="CAN: from T [s] the board sends nothing (commands still arrive)")
    ap.add_argument("--bus-off-at", type=float, default=None,
                    help="CAN: at T [s] the board goes bus-off (nothing in or out)")
    ap.add_argument("--bus-off-for", type=float, default=None,
                    help="CAN: back on the bus after S seconds (default: never)")
    ap.add_argument("--faults-from", choices=("start", "armed"), default="start",
                    help="what the fault times T count from: the emulator's start, or axis 0 "
                    "first entering closed-loop control")
    ap.add_argument("--uncalibrated", action="store_true",
                    help="a board whose motor and encoder are not calibrated: it refuses "
                         "closed loop with INVALID_STATE")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--duration", type=float, default=None, help="exit after this long [s]")
    ap.add_argument("--rt-priority", type=int, default=0,
                    help="run at SCHED_FIFO with this priority (1-99): the emulated device "
                    "stands for a board with its own processor, which a busy host should not "
                    "starve (0: the normal scheduler)")
    args = ap.parse_args(argv)
    if not 0 <= args.rt_priority <= 99:
        ap.error(f"--rt-priority = {args.rt_priority}: allowed range is [0, 99]")
    for name in ("drop", "corrupt"):
        if not 0.0 <= getattr(args, name) <= 1.0:
            ap.error(f"--{name} = {getattr(args, name)}: allowed range is [0, 1]")
    if args.latency < 0:
        ap.error(f"--latency = {args.latency}: allowed range is [0, inf) s")
    from hopper_hw.device import FIRMWARES

    allowed = [".".join(map(str, f)) for f in FIRMWARES]
    if args.firmware not in allowed:
        ap.error(f"--firmware = {args.firmware}: allowed: {', '.join(allowed)}")
    if args.can_interface and args.firmware == "0.5.6":
        args.firmware = "0.6.11"  # CANSimple as 0.6 has it (Get_Version, Get_Error, SDO)
    if args.can_interface and not args.can_channel:
        if args.can_interface != "udp_multicast":
            ap.error(f"--can-interface {args.can_interface} needs --can-channel")
        args.can_channel = DEFAULT_GROUP
    if not 0 <= args.node_id <= 62:
        ap.error(f"--node-id = {args.node_id}: allowed range is [0, 62]")
    return args


def corrupt_checksum(reply: bytes) -> bytes:
    star = reply.rfind(b"*")
    if star < 0:  # no checksum to corrupt: garble the text instead
        return b"#" + reply
    value = int(reply[star + 1:].rstrip(b"\r\n"))
    return reply[:star + 1] + b"%d" % ((value + 1) % 256) + b"\r\n"


def make_device(args: argparse.Namespace) -> Device:
    from hopper_sim.params import HopperParams, load_yaml_section, params_from_yaml

    if args.params:  # the plant's section of the graph's YAML: the same robot as the simulator
        params = params_from_yaml(args.params, "plant")
        drop = float(load_yaml_section(args.params, "plant").get("drop_height",
                                                                 DeviceConfig.drop_height))
    else:
        params, drop = HopperParams(), DeviceConfig.drop_height
    firmware = tuple(int(v) for v in args.firmware.split("."))
    device = Device(params, DeviceConfig(drop_height=drop, calibrated=not args.uncalibrated,
                                         firmware=(firmware[0], firmware[1], firmware[2])),
                    t0=0.0)
    return device


def realtime(args: argparse.Namespace) -> list[int]:
    """SCHED_FIFO if asked, and a stop flag that SIGINT and SIGTERM set."""
    if args.rt_priority:
        from hopper_runtime.sched import fifo_process

        try:
            fifo_process(args.rt_priority, lambda text: print(f"emulator: {text}", flush=True))
            print(f"emulator: SCHED_FIFO priority {args.rt_priority}", flush=True)
        except OSError as exc:
            print(f"emulator: SCHED_FIFO refused ({exc}); normal scheduler", flush=True)
    stop: list[int] = []
    if threading.current_thread() is threading.main_thread():  # (a test serves in a thread)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.append(1))
    return stop


def serve(args: argparse.Namespace) -> int:
    if args.can_interface:
        return serve_can(args)
    device = make_device(args)
    clock = DeviceClock(device)
    rng = random.Random(args.seed)
    link = Path(args.link) if args.link else None
    pty: Pty | None = Pty(link)
    print(f"emulated ODrive (firmware {args.firmware}) on {pty.path}"
          + (f" (link {link})" if link else ""), flush=True)
    faults = FaultClock(device, args.faults_from == "armed")
    stop = realtime(args)
    discards = device.v06  # 0.6 drops a reply made while the previous one is being sent
    buf = b""
    unplugged_at = None
    try:
        while not stop:
            now = clock.now()
            if args.duration is not None and now > args.duration:
                break
            if pty is not None and unplugged_at is None \
                    and due(args.unplug_at, faults.since(now)):
                pty.close()
                pty, buf, unplugged_at = None, b"", now
                print(f"unplugged at {now:.2f} s", flush=True)
            if pty is None:
                device.advance(now)
                if args.replug_after is not None and unplugged_at is not None \
                        and now >= unplugged_at + args.replug_after:
                    pty = Pty(link)
                    print(f"plugged in again at {now:.2f} s on {pty.path}", flush=True)
                time.sleep(0.0005)
                continue
            ready, _, _ = select.select([pty.master], [], [], 0.0005)
            if not ready:
                device.advance(clock.now())
                continue
            try:
                data = os.read(pty.master, 4096)
            except OSError:  # the other end closed: keep serving, a driver may come back
                data = b""
                time.sleep(0.001)
            buf += data
            answered = False  # a reply went out for a request of this read
            while True:
                cut = min((i for i in (buf.find(b"\n"), buf.find(b"\r"), buf.find(b"!"))
                           if i >= 0), default=-1)
                if cut < 0:
                    break
                line, buf = buf[:cut], buf[cut + 1:]
                if len(line) > 256:  # the firmware's line limit: overlong lines are dropped
                    continue
                reply = device.handle_line(line, clock.now())
                if reply is None:
                    continue
                if discards and answered:
                    device.counts["replies_discarded"] = \
                        device.counts.get("replies_discarded", 0) + 1
                    continue
                answered = True
                if rng.random() < args.drop:
                    continue
                if rng.random() < args.corrupt:
                    reply = corrupt_checksum(reply)
                if args.latency > 0:
                    time.sleep(args.latency)
                    clock.resume()  # the added latency is the link's, not excused
                try:
                    os.write(pty.master, reply)
                except OSError:
                    pass
    finally:
        if pty is not None:
            pty.close()
        if link is not None and link.is_symlink():  # no dangling --link once the device is gone
            link.unlink()
        print(f"emulator: {device.counts}", flush=True)
    return 0


def serve_can(args: argparse.Namespace, stop: list[int] | None = None,
              boards: list | None = None) -> int:
    """CANSimple on a python-can bus, in real time, until Ctrl-C, ``--duration`` or an entry
    in ``stop`` (the board is appended to ``boards``, for a test that serves in a thread)."""
    import can

    from hopper_hw import odrive_can as ocan
    from hopper_hw.device_can import CanBoard, Frame, endpoints_json

    device = make_device(args)
    board = CanBoard(device, args.node_id)
    if boards is not None:
        boards.append(board)
    if args.endpoints:  # written whole, then renamed: a reader never sees half of it
        tmp = Path(args.endpoints + ".new")
        tmp.write_text(endpoints_json(device.config.firmware))
        tmp.replace(args.endpoints)
    clock = DeviceClock(device)
    faults = FaultClock(device, args.faults_from == "armed")
    rng = random.Random(args.seed)
    try:
        bus = can.Bus(interface=args.can_interface, channel=args.can_channel)
    except (can.CanError, OSError, ValueError) as exc:
        print(f"emulator: cannot open CAN {args.can_interface} {args.can_channel}: {exc}",
              file=sys.stderr, flush=True)
        return 1
    print(f"emulated ODrive (firmware {args.firmware}) on CAN {args.can_interface} "
          f"{args.can_channel}, node ids {args.node_id} and {args.node_id + 1}", flush=True)
    stop = realtime(args) if stop is None else stop
    counts = board.counts  # the transport's counts beside the board's
    counts.update(frames_dropped=0, frames_unsent=0, echoes=0, to_wire_us=[0, 0])
    # udp_multicast hands a sender its own frames back (python-can cannot turn that off); a
    # CAN controller never receives its own, so each is dropped as it comes back
    echoes: collections.Counter = collections.Counter()
    loopback = args.can_interface == "udp_multicast"

    def off_bus(now: float) -> bool:
        t, span, since = args.bus_off_at, args.bus_off_for, faults.since(now)
        return due(t, since) and (span is None or not due(t + span, since))

    def send(frames: list, now: float) -> None:
        for f in frames:
            if off_bus(now) or due(args.silent_at, faults.since(now)) \
                    or rng.random() < args.drop:
                counts["frames_unsent"] += 1
                continue
            try:
                bus.send(can.Message(arbitration_id=f.arbitration_id, data=f.data,
                                     is_extended_id=False))
                if loopback:
                    echoes[(f.arbitration_id, bytes(f.data))] += 1
            except can.CanError:
                counts["frames_unsent"] += 1

    # both nodes' estimates sent over udp_multicast, oldest first: (frame, the time it was
    # made for, its axis). Each estimate is of the moment its frame goes on the wire, as a
    # board's is of its last control tick (8 kHz): this process's own time from making a
    # frame to the send (45-70 us for the motor's measured on a slow shared 2-core host, the
    # body's some 40 us more: it goes after the motor's) is carried by the estimate's
    # velocity. The echoes say how long that took: each block's median corrects it
    made: collections.deque = collections.deque(maxlen=64)
    estimates = {ocan.arbitration_id(args.node_id + i, ocan.GET_ENCODER_ESTIMATES): i
                 for i in range(len(device.axes))}
    to_wire = [0.0] * len(device.axes)  # s from making a frame to its kernel send time
    late: list[list[float]] = [[] for _ in device.axes]  # echo time less the time made for
    if loopback:
        board.leave = lambda i: clock.now() + to_wire[i]

    def emit(upto: float) -> None:
        """The cyclic frames due by ``upto``, each of the model at its own due time."""
        if board.next_due() <= upto:
            frames = board.cyclic(upto)
            if loopback:
                made.extend((f.arbitration_id, bytes(f.data),
                             board.left[estimates[f.arbitration_id]])
                            for f in frames if f.arbitration_id in estimates)
            send(frames, clock.now())

    def went(own: tuple[int, bytes], at: float) -> None:
        """An echo, at ``at``, of an estimate of ours."""
        while made and made[0][:2] != own:
            made.popleft()  # (its echo lost)
        if not made:
            return
        i = estimates[own[0]]
        late[i].append(at - made.popleft()[2])
        if len(late[i]) == TO_WIRE_BLOCK:
            to_wire[i] = max(0.0, to_wire[i] + statistics.median(late[i]))
            counts["to_wire_us"] = [round(t * 1e6) for t in to_wire]
            late[i].clear()

    def take(msg) -> None:
        """Every frame waiting, each at the time it came off the bus (its receive time), as a
        board's CAN interrupt takes it (a frame handled when this loop gets to it would act
        late by the loop's own work), after the cyclic frames the board's timer made before
        it."""
        while msg is not None:
            now = clock.now()
            at = now - max(time.time() - msg.timestamp, 0.0) if msg.timestamp else now
            own = (msg.arbitration_id, bytes(msg.data))
            if not msg.is_remote_frame and echoes[own] > 0:
                echoes[own] -= 1
                counts["echoes"] += 1
                if own[0] in estimates:
                    went(own, at)
            elif not msg.is_extended_id and not msg.is_error_frame:
                emit(at)
                if off_bus(now) or rng.random() < args.drop:
                    counts["frames_dropped"] += 1
                else:
                    send(board.handle(Frame(msg.arbitration_id, bytes(msg.data),
                                            msg.is_remote_frame), at), now)
            msg = bus.recv(0.0)

    try:
        while not stop:
            now = clock.now()
            if args.duration is not None and now > args.duration:
                break
            take(bus.recv(min(max(board.next_due() - now, 0.0), 0.0005)))
            emit(clock.now())
    finally:
        bus.shutdown()
        print(f"emulator: {device.counts} {board.counts}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> None:
    sys.exit(serve(parse_args(argv if argv is not None else sys.argv[1:])))


if __name__ == "__main__":
    main()
