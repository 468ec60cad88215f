"""RecorderPace: the lockstep plant's brake for a recorder that falls behind."""

import pytest

from hopper_sim.recorder_pace import RecorderPace


def test_no_recorder_never_holds():
    pace = RecorderPace(max_lag=0.25)
    assert not pace.hold(100.0)
    assert pace.holds == 0


@pytest.mark.parametrize("lag, held", [(0.2, False), (0.25, False), (0.26, True), (3.0, True)])
def test_holds_only_beyond_max_lag(lag, held):
    pace = RecorderPace(max_lag=0.25)
    pace.progress(1.0)
    assert pace.hold(1.0 + lag) is held
    assert pace.holding is held


def test_hold_releases_when_the_recorder_catches_up():
    pace = RecorderPace(max_lag=0.25)
    pace.progress(1.0)
    assert pace.hold(1.5)
    assert not pace.release(1.5, recorder_alive=True)
    pace.progress(1.2)
    assert not pace.release(1.5, recorder_alive=True)  # still 0.3 s behind
    pace.progress(1.3)
    assert pace.release(1.5, recorder_alive=True)
    assert not pace.holding and pace.holds == 1 and pace.abandoned == 0
    assert pace.hold(1.5) is False  # caught up: the next sample goes at once


def test_a_live_recorder_is_waited_for_however_long_it_takes():
    pace = RecorderPace(max_lag=0.25)
    pace.progress(1.0)
    assert pace.hold(2.0)
    assert not any(pace.release(2.0, recorder_alive=True) for _ in range(10_000))
    assert pace.holding and pace.abandoned == 0


def test_a_gone_recorder_is_given_up_until_it_reports():
    pace = RecorderPace(max_lag=0.25)
    pace.progress(1.0)
    assert pace.hold(2.0)
    assert pace.release(2.0, recorder_alive=False)
    assert pace.abandoned == 1
    assert not pace.hold(50.0)  # no brake any more...
    pace.progress(49.0)
    assert pace.hold(50.0)  # ...until it reports again


def test_a_reset_plant_clock_is_not_a_lag():
    pace = RecorderPace(max_lag=0.25)
    pace.progress(7.0)
    assert not pace.hold(0.001)


def test_a_bad_lag_is_refused():
    with pytest.raises(ValueError, match="max_lag"):
        RecorderPace(max_lag=0.0)
