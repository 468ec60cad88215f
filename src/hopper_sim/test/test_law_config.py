"""The laws' configuration: frozen, validated when built, one error type naming the field."""

import dataclasses

import pytest

from hopper_sim.law_config import LawConfig
from hopper_sim.params import HopperParams, ParameterError


@pytest.mark.parametrize(("changes", "match"), [
    ({"law": "jump"}, r"law = 'jump': allowed: paper, raibert, height"),
    ({"kp": -1.0}, r"kp = -1.0: allowed range is \[0, inf\)"),
    ({"kd": float("nan")}, r"kd = nan: allowed range"),
    ({"taubar": "1.2"}, r"taubar = '1.2': a number is required"),
    ({"height_gain": True}, r"height_gain = True: a number"),
    ({"target_apex": 0.6}, r"target_apex = 0.6: allowed range is \[0, 0.5\] m"),
])
def test_a_bad_field_is_refused_when_built_by_name_with_its_range(changes, match):
    with pytest.raises(ParameterError, match=match):
        LawConfig(**changes)
    with pytest.raises(ParameterError, match=match):
        LawConfig().replace(**changes)


def test_frozen_and_numbers_become_floats():
    cfg = LawConfig(kp=100)
    assert isinstance(cfg.kp, float) and cfg.kp == 100.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.kp = 5.0  # type: ignore[misc]


def test_the_torque_level_is_checked_against_the_robot():
    prm = HopperParams()
    assert LawConfig(taubar=1.7).check(prm).taubar == 1.7
    with pytest.raises(ParameterError, match=r"taubar = 1.78: allowed range is \[0, 1.78\) Nm"):
        LawConfig(taubar=prm.tau_hat).check(prm)


def test_from_a_section_takes_its_keys_and_the_overrides_that_are_set():
    cfg = LawConfig.from_section({"law": "height", "taubar": 1.4, "state_timeout": 0.02},
                                 kp=90.0, kd=None)
    assert (cfg.law, cfg.taubar, cfg.kp, cfg.kd) == ("height", 1.4, 90.0, LawConfig().kd)
