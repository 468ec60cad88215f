"""The driver's serial link on a real pseudo-terminal: a write that the port took is never
failed because the host held the driver's thread meanwhile, and one the port cannot take is."""

import os
import time

import pytest
import serial.serialutil

from hopper_hw import motor
from hopper_hw.motor import LinkError, SerialLink


@pytest.fixture
def pty_link():
    master, slave = os.openpty()
    link = SerialLink(os.ttyname(slave))
    link.open()
    try:
        yield link, master
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def _held_clock(monkeypatch, step: float) -> None:
    """Every look at the monotonic clock finds ``step`` s more gone, as if the thread had been
    held that long between any two of them (pyserial's timeouts read the same clock)."""
    now = [time.monotonic()]

    def clock() -> float:
        now[0] += step
        return now[0]

    monkeypatch.setattr(time, "monotonic", clock)
    monkeypatch.setattr(serial.serialutil.Timeout, "TIME", staticmethod(clock))


def test_a_write_the_port_took_is_not_failed_however_long_the_thread_was_held(
        pty_link, monkeypatch):
    link, master = pty_link
    _held_clock(monkeypatch, 10 * motor.WRITE_LIMIT)
    link.write(b"c 0 0.250000\n")  # pyserial's write with its write_timeout fails this one
    assert os.read(master, 100) == b"c 0 0.250000\n"


def test_a_port_that_takes_nothing_fails_the_write_after_the_limit(pty_link):
    link, master = pty_link
    with pytest.raises(LinkError, match="the port took none of .* bytes for 0.05 s"):
        for _ in range(10_000):  # nobody reads the other end: its buffer fills
            link.write(b"f 0\n" * 64)
    assert os.read(master, 1 << 20).startswith(b"f 0\nf 0\n")  # what it took came through
