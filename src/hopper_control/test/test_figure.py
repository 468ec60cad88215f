import math

import pytest

from hopper_control.figure import Decimator, LegFigure


def _by_name(parts):
    return {p.name: p for p in parts}


def test_spring_drawn_length_shrinks_by_its_compression():
    s0, l0 = 0.608, 0.595
    fig = LegFigure(l0)
    rest = None
    for z, p in [(0.595, 0.0), (0.55, 0.0), (0.52, 0.02), (0.50, 0.045), (0.58, 0.01)]:
        spring = _by_name(fig.parts(z, p, stance=True))["spring"]
        length = spring.top - spring.bottom
        compression = s0 - z + p
        if rest is None:
            rest = length + compression
        assert length + compression == pytest.approx(rest, abs=1e-12)
        assert spring.points[0][2] == pytest.approx(spring.bottom)
        assert spring.points[-1][2] == pytest.approx(spring.top)


def test_toe_on_the_ground_in_stance_and_hanging_l0_below_the_body_in_flight():
    fig = LegFigure(0.595)
    stance = _by_name(fig.parts(0.55, 0.01, stance=True))
    flight = _by_name(fig.parts(0.75, 0.0, stance=False))
    assert stance["lower_leg"].bottom == 0.0
    assert flight["lower_leg"].bottom == pytest.approx(0.75 - 0.595)
    assert flight["body"].bottom == 0.75
    # stacked from the toe up: lower leg, spring, nut, body
    for parts in (stance, flight):
        order = [parts["lower_leg"].bottom, parts["lower_leg"].top, parts["spring"].top,
                 parts["ball_nut"].top, parts["body"].bottom, parts["body"].top]
        assert order == sorted(order)


def test_nut_moves_down_the_screw_by_its_travel():
    fig = LegFigure(0.595)
    a = _by_name(fig.parts(0.6, 0.0, stance=False))["ball_nut"]
    b = _by_name(fig.parts(0.6, 0.03, stance=False))["ball_nut"]
    assert a.top - b.top == pytest.approx(0.03)


def test_bad_leg_length_refused():
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="l0"):
            LegFigure(bad)


def test_decimator_keeps_one_sample_per_period_of_sample_time():
    d = Decimator(30.0)
    times = [i * 1e-3 for i in range(3001)]  # 3 s at 1 kHz
    kept = [t for t in times if d.due(t)]
    assert len(kept) == 91  # t = 0 and every 1/30 s
    gaps = [b - a for a, b in zip(kept, kept[1:])]
    assert max(gaps) < 1 / 30 + 1e-3 and min(gaps) > 1 / 30 - 1e-3  # on the 1 ms grid
    assert d.due(0.0)  # time went back (a reset): starts again
    assert not Decimator(0.0).due(0.0)
    with pytest.raises(ValueError, match="rate"):
        Decimator(-1.0)
