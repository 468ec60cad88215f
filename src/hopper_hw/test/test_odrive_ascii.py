"""The ODrive ASCII framing, checked against bytes worked out by hand from the protocol's
documented rules (doc/ascii-protocol.md and ascii_protocol.cpp of firmware 0.5.x)."""

import math

import pytest

from hopper_hw import odrive_ascii as oa


def test_checksum_is_the_xor_of_the_bytes_before_the_star():
    # 'u'=0x75 ^ ' '=0x20 ^ '0'=0x30 ^ ' '=0x20 = 0x45 = 69
    assert oa.frame("u 0") == b"u 0 *69\n"
    # 'f'=0x66 ^ ' ' ^ '1'=0x31 ^ ' ' = 0x57 = 87
    assert oa.frame("f 1") == b"f 1 *87\n"
    assert oa.frame("sc", with_checksum=False) == b"sc\n"


@pytest.mark.parametrize("bad", ["c 0 1\n", "f 0;x", "r a*3", "w x!"])
def test_framing_characters_inside_a_command_are_refused(bad):
    with pytest.raises(ValueError, match="framing character"):
        oa.frame(bad)


def test_torque_command_text_and_non_finite_refused():
    assert oa.torque_command(0, -0.25) == "c 0 -0.250000"
    for v in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match="not finite"):
            oa.torque_command(0, v)


def test_replies_with_checksums_parse_and_bad_ones_are_refused():
    # the device prints 'f' with %f and appends *<xor> and \r\n when the request had one
    text = b"1.500000 -2.250000"
    line = text + b"*%d\r\n" % oa.checksum(text)
    assert oa.parse_feedback(oa.parse_reply(line, True)) == oa.Feedback(1.5, -2.25)
    with pytest.raises(oa.ProtocolError, match="checksum"):
        oa.parse_reply(text + b"*%d\r\n" % (oa.checksum(text) ^ 1), True)
    with pytest.raises(oa.ProtocolError, match="no checksum"):
        oa.parse_reply(text + b"\r\n", True)
    assert oa.parse_reply(b"8\r\n", False) == "8"


@pytest.mark.parametrize("reply", [b"invalid property", b"invalid motor 3",
                                   b"invalid command format", b"unknown command",
                                   b"not implemented"])
def test_every_error_reply_of_the_firmware_raises(reply):
    with pytest.raises(oa.ProtocolError, match="device error"):
        oa.parse_reply(reply + b"\r\n", False)


@pytest.mark.parametrize("text", ["1.0", "a b", "1.0 nan", "1 2 3"])
def test_feedback_needs_two_finite_numbers(text):
    with pytest.raises(oa.ProtocolError):
        oa.parse_feedback(text)


def test_values_print_like_the_device_and_errors_are_named():
    assert [oa.format_value(v) for v in (True, 8, 0.1)] == ["1", "8", "0.100000"]
    assert oa.describe_axis_error(0x800) == "WATCHDOG_TIMER_EXPIRED"
    assert (oa.describe_axis_error(0x801 | 0x10000)
            == "INVALID_STATE|WATCHDOG_TIMER_EXPIRED|0x10000")
    assert oa.describe_axis_error(0) == "none"
