"""Typed config: paper defaults, Hydra overrides, and one-line errors for bad overrides."""

from __future__ import annotations

import pytest

from sdagger_cli.config.load import load_config
from sdagger_cli.config.schema import Config
from sdagger_cli.errors import UserInputError


def test_defaults_match_the_paper():
    cfg = load_config()
    # Section "Expert Policy": l_ref = 1 m, k_steering = 5, V_cruise = 13.8 m/s, k_speed = 10.
    assert cfg.expert.l_ref == 1.0
    assert cfg.expert.k_steering == 5.0
    assert cfg.expert.v_cruise == 13.8
    assert cfg.expert.k_speed == 10.0
    # Table "Threshold Values in Labeling Process".
    assert cfg.labels.tau_safe == 0.5
    assert cfg.labels.tau_turn_deg == 0.25
    assert cfg.labels.tau_speed_turn == 10.0
    assert cfg.labels.tau_speed_straight == 13.75
    # tau_safe = 0.5 "yields 0.25 deg for the steering angle and 1 m/s for the speed".
    assert cfg.labels.steering_deg_at_tau_safe == 0.25
    assert cfg.labels.speed_at_tau_safe == 1.0
    # Camera frames and the paper's ROI.
    assert (cfg.camera.height, cfg.camera.width) == (144, 256)
    assert (cfg.camera.roi_height, cfg.camera.roi_width) == (59, 255)


def test_dataclass_defaults_equal_the_shipped_conf():
    """``Config()`` (what ``gymnasium.make`` gets without a config) must be the same config
    that ``conf/`` composes, or the env and the CLI silently disagree."""
    assert Config().to_dict() == load_config().to_dict()


def test_override_changes_only_that_value():
    base = load_config()
    cfg = load_config(["expert.v_cruise=12"])
    assert cfg.expert.v_cruise == 12.0
    assert isinstance(cfg.expert.v_cruise, float)
    changed = cfg.to_dict()
    changed["expert"]["v_cruise"] = base.expert.v_cruise
    assert changed == base.to_dict()


def test_several_overrides_and_lists():
    cfg = load_config(["env.cameras=[front,left,right]", "env.max_seconds=5",
                       "loop.iterations=3"])
    assert cfg.env.cameras == ["front", "left", "right"]
    assert cfg.env.max_seconds == 5.0
    assert cfg.loop.iterations == 3
    assert load_config(["env.cameras=[]"]).env.cameras == []


def _one_line_error(overrides: list[str]) -> str:
    with pytest.raises(UserInputError) as info:
        load_config(overrides)
    message = str(info.value)
    assert message.strip(), "empty error message"
    assert "\n" not in message.strip(), f"not one line: {message!r}"
    assert info.value.exit_code == 2
    return message


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ("expert.bogus=1", "bogus"),  # unknown key (Hydra refuses to override it)
        ("+expert.bogus=1", "bogus"),  # added with +: the typed schema refuses it
        ("nosuchgroup.x=1", "nosuchgroup"),
    ],
)
def test_unknown_key_override(override, fragment):
    assert fragment in _one_line_error([override])


def test_ill_typed_override():
    message = _one_line_error(["expert.v_cruise=abc"])
    assert "v_cruise" in message


@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("env.dt=-1", "env.dt"),
        ("env.dt=0", "env.dt"),
        ("expert.v_cruise=-3", "expert.v_cruise"),
        ("expert.k_speed=-1", "expert.k_speed"),
        ("env.cameras=[front,top]", "env.cameras"),
        ("camera.roi_width=300", "camera.roi_width"),
        ("train.threads=0", "train.threads"),
        ("loop.rollout_cars=0", "loop.rollout_cars"),
        ("loop.calibration_steps=0", "loop.calibration_steps"),
        ("loop.protocol=fixed", "loop.protocol"),
        ("loop.query_rate=1.5", "loop.query_rate"),
        ("loop.query_rate=0", "loop.query_rate"),
        ("data.side_steering_offset_deg=-1", "data.side_steering_offset_deg"),
    ],
)
def test_out_of_range_override(override, key):
    assert key in _one_line_error([override])


def test_override_without_equals_sign():
    assert "expert.v_cruise" in _one_line_error(["expert.v_cruise"])
