"""The recorder's account of what it did not get, and what the analysis makes of it."""

import numpy as np
import pytest

from hopper_bag.losses import KEY, MAX_SPANS, Losses, TopicLosses, from_custom_data


def test_a_skip_in_the_sequence_numbers_counts_the_messages_between():
    acc = Losses()
    assert [acc.skipped("/a", s) for s in (5, 6, 7, 10, 11, 20)] == [0, 0, 0, 2, 0, 8]
    assert acc.skipped("/b", 3) == 0  # each topic on its own; the first skips nothing


def test_a_writer_that_numbers_from_one_again_is_a_new_writer_not_a_loss():
    acc = Losses()
    for s in range(1, 100):
        acc.skipped("/a", s)
    assert acc.skipped("/a", 1) == 0 and acc.skipped("/a", 2) == 0 and acc.skipped("/a", 5) == 2


def test_the_account_reads_back_from_custom_data_and_keeps_its_spans_bounded():
    acc = Losses()
    acc.add("/hopper/sensors", 3, 1_000, 5_000)
    acc.add("/hopper/markers", 7, None, None)  # a topic without stamps: counted only
    assert acc.total() == 10 and acc.summary() == "/hopper/sensors 3, /hopper/markers 7"
    back = from_custom_data({KEY: acc.to_text(), "other": "x"})
    assert back == {"/hopper/sensors": TopicLosses(3, [[1_000, 5_000, 3]]),
                    "/hopper/markers": TopicLosses(7, [])}
    for k in range(MAX_SPANS + 5):
        acc.add("/s", 1, 10 * k, 10 * k + 5)
    spans = acc.topics["/s"].spans
    assert len(spans) == MAX_SPANS and acc.topics["/s"].lost == MAX_SPANS + 5
    assert spans[-1] == [10 * (MAX_SPANS - 1), 10 * (MAX_SPANS + 4) + 5, 6]  # widened
    assert from_custom_data({}) == {} and from_custom_data(None) == {}
    with pytest.raises(ValueError, match=KEY):
        from_custom_data({KEY: '{"/a": {"lost": 1}}'})


def _run(t, lost=None, applied=None):
    from hopper_ident.analysis import Run
    from hopper_sim.params import HopperParams

    z = np.zeros(len(t))
    return Run(np.asarray(t), z, z, z, z, z, None, [], HopperParams(), "hardware", applied,
               lost)


def test_the_periods_the_recorder_lost_count_as_gaps():
    from hopper_ident.analysis import gaps

    ns = [1_798_000_000_000_000_000 + k * 1_000_000 for k in range(1000)]
    t = np.array([n // 10**9 + (n % 10**9) * 1e-9 for n in ns])  # as load() reads stamps
    assert gaps(_run(t)).size == 0
    # a lost sample between samples 100 and 101 (a hardware period: no stamp gap to see), and
    # torque writes lost between two written at 500.3 and 503.7 ms
    lost = {"/hopper/sensors": TopicLosses(1, [[ns[100], ns[101], 1]]),
            "/hopper/applied_torque": TopicLosses(4, [[ns[500] + 300_000, ns[503] + 700_000,
                                                      4]]),
            "/joint_states": TopicLosses(9, [[ns[700], ns[800], 9]])}  # not the replay's
    run = _run(t, lost)
    assert list(gaps(run)) == [100, 500, 501, 502, 503]
    assert "1 messages of /hopper/sensors" in run.lacks() and _run(t).lacks() == ""
    # torque writes that stop 0.6 s before the samples do: the torque past them is not known
    writes = np.column_stack([t[:400:2], np.full(200, 0.5)])  # the last at t[398]
    assert list(gaps(_run(t, applied=writes))) == list(range(419, 999))  # > 20 ms after it


def _hardware_bag(path, written, awaiting, recorded, lost):
    """A bag with a driver's report (``written`` torque writes, ``awaiting`` their echo),
    ``recorded`` torque writes and ``lost`` of them in the recorder's account."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message

    from hopper_bag.writer import BagWriter
    from hopper_msgs.msg import AppliedTorque

    w = BagWriter(path)
    w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    w.add_topic("/hopper/applied_torque", "hopper_msgs/msg/AppliedTorque")
    for k in range(recorded):
        w.write("/hopper/applied_torque", serialize_message(AppliedTorque(torque=0.1 * k)), k)
    report = DiagnosticArray(status=[DiagnosticStatus(name="hopper/driver", values=[
        KeyValue(key="torques_written", value=str(written)),
        KeyValue(key="torques_awaiting_echo", value=str(awaiting))])])
    w.write("/diagnostics", serialize_message(report), recorded + 1)
    if lost:
        acc = Losses()
        acc.add("/hopper/applied_torque", lost, 1, 2)
        w.custom_data[KEY] = acc.to_text()
    w.close()
    return path


def test_a_hardware_bag_is_checked_against_the_drivers_count_of_its_writes(tmp_path):
    from hopper_bag.audit import audit_writes

    full = audit_writes(_hardware_bag(tmp_path / "a", 100, 0, 100, 0))
    assert full is not None and full.missing == 0
    assert audit_writes(_hardware_bag(tmp_path / "b", 100, 0, 60, 40)).missing == 0  # counted
    short = audit_writes(_hardware_bag(tmp_path / "c", 100, 0, 60, 10))
    assert short is not None and (short.recorded, short.lost, short.missing) == (60, 10, 30)
    # writes whose echo the driver still awaited were not yet published at its report
    assert audit_writes(_hardware_bag(tmp_path / "d", 100, 5, 95, 0)).missing == 0
    from hopper_bag.writer import BagWriter

    w = BagWriter(tmp_path / "e")  # no driver: nothing to check
    w.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    w.close()
    assert audit_writes(tmp_path / "e") is None
