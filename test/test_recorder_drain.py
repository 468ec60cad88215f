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
