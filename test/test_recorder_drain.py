"""The recorder stops once the control chain's streams have answered the newest sample."""

from hopper_bag.drain import behind


def test_a_stream_that_has_not_answered_the_newest_sample_is_waited_for():
    newest = {"/hopper/state": 4_000_000, "/hopper/torque_command": 5_000_000}
    alive = {"/hopper/state": True, "/hopper/torque_command": True}
    assert behind(5_000_000, newest, alive) == ["/hopper/state"]
    assert behind(5_000_000, {**newest, "/hopper/state": 5_000_000}, alive) == []


def test_a_stream_without_a_writer_or_before_any_sample_is_not_waited_for():
    newest = {"/hopper/state": None, "/hopper/torque_command": 3_000_000}
    assert behind(5_000_000, newest, {"/hopper/state": True,
                                      "/hopper/torque_command": False}) == ["/hopper/state"]
    assert behind(5_000_000, newest, {"/hopper/state": False,
                                      "/hopper/torque_command": False}) == []
    assert behind(None, newest, {"/hopper/state": True, "/hopper/torque_command": True}) == []


def test_after_a_reset_an_older_stamp_is_not_taken_for_an_answer():
    # the plant's clock started again at 0: a state from before the reset does not answer
    newest = {"/hopper/state": 7_999_000_000}
    assert behind(2_000_000, newest, {"/hopper/state": True}) == ["/hopper/state"]


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, dt: float) -> None:
        self.t += dt


def _queue(topic, published_ns, recorded):
    """(topic, take, record) over messages published at ``published_ns``; the message is its
    own publication time."""
    waiting = [(ns, {"source_timestamp": ns}) for ns in published_ns]
    return (topic, lambda: waiting.pop(0) if waiting else None,
            lambda data, info: recorded.setdefault(topic, []).append(data))


def test_stopping_takes_what_was_published_before_the_stop_and_not_after():
    from hopper_bag.drain import drain

    clock, got = _Clock(), {}
    takes = [_queue("/hopper/applied_torque", [1, 2, 3, 11, 12], got),
             _queue("/diagnostics", [5, 15], got), _queue("/clock", [], got)]
    assert drain(takes, lambda: [], 10, 5.0, clock, clock.sleep) == ([], [])
    assert got == {"/hopper/applied_torque": [1, 2, 3], "/diagnostics": [5]}
    assert clock.t < 1.0  # the quiet topic was given up on after QUIET, not the limit


def test_stopping_records_a_late_streams_answer_even_if_sent_after_the_stop():
    from hopper_bag.drain import drain

    clock, got = _Clock(), {}
    takes = [_queue("/hopper/sensors", [8, 9], got),
             _queue("/hopper/state", [8, 9, 20, 21], got)]

    def late():  # the state stream answers sample 9 with the message published at 20
        return [] if got.get("/hopper/state", [None])[-1] == 20 else ["/hopper/state"]

    assert drain(takes, late, 10, 5.0, clock, clock.sleep) == ([], [])
    assert got == {"/hopper/sensors": [8, 9], "/hopper/state": [8, 9, 20]}


def test_a_stream_that_never_answers_holds_stopping_only_until_the_limit():
    from hopper_bag.drain import drain

    clock, got = _Clock(), {}
    takes = [_queue("/hopper/sensors", [8, 9], got), _queue("/hopper/state", [8], got)]
    assert drain(takes, lambda: ["/hopper/state"], 10, 2.0, clock,
                 clock.sleep) == (["/hopper/state"], [])
    assert 2.0 <= clock.t < 2.1 and got == {"/hopper/sensors": [8, 9], "/hopper/state": [8]}
