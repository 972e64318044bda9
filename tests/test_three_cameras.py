"""Eq. 3cam's side-camera steering offset (data.side_steering_offset_deg) and where it comes from.

The paper offsets the side labels by its camera angle gamma; in our alpha units that asks for a
curvature of gamma per metre. The default offset is instead the expert's own answer to a view
yawed by gamma, and the first test derives it from the expert rather than restating it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdagger_cli.config.load import load_config
from sdagger_cli.data.samples import camera_labels, expert_view_labels, record_state
from sdagger_cli.errors import UserInputError
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env

SIDES = ("front", "left", "right")


@pytest.fixture(scope="module")
def config():
    return load_config(["data.cameras=[front,left,right]"])


def _straight_s(track, margin: float = 5.0) -> float:
    """An arc length in the middle of the train track's first straight (alpha = 0 there)."""
    for s in np.arange(0.0, track.length, 1.0):
        if all(abs(track.curvature_at(s + d)) < 1e-12 for d in (-margin, 0.0, margin)):
            return float(s)
    raise AssertionError("no straight on the train track")


def test_default_offset_is_the_experts_answer_to_a_yawed_view(config):
    env = make_env("train", config)
    expert = Expert(env.track, config.expert)
    s = _straight_s(env.track)
    env.place(s, 0.0, 0.0, 10.0)
    state = env.state
    assert abs(state.lateral) < 1e-9 and abs(state.course - env.track.heading_at(s)) < 1e-9
    front = expert.act(state)
    assert abs(front[0]) < 1e-12  # centred on a straight: the expert steers straight ahead

    gamma = math.radians(config.camera.side_yaw_deg)
    offset_deg = config.data.side_steering_offset_deg
    viewed = expert_view_labels(env, state, front, SIDES, gamma, config)
    left_deg, right_deg = np.degrees(viewed[1:, 0] - viewed[0, 0])
    # The left camera sees the road as a car yawed left (+gamma) would: the expert steers right.
    assert left_deg == pytest.approx(-offset_deg, abs=1e-3)
    assert right_deg == pytest.approx(offset_deg, abs=1e-3)
    np.testing.assert_allclose(viewed[:, 1], front[1], rtol=1e-6)  # yaw leaves speed alone
    # ... which is k_heading * gamma, and well below the camera angle the paper uses.
    assert offset_deg == pytest.approx(config.expert.k_heading * config.camera.side_yaw_deg)
    assert offset_deg < config.camera.side_yaw_deg

    p_speed = config.data.p_speed
    offset = math.radians(offset_deg)
    eq3cam = camera_labels(front, SIDES, offset, p_speed)
    side_speed = front[1] - p_speed
    expected = [front, (front[0] - offset, side_speed), (front[0] + offset, side_speed)]
    np.testing.assert_allclose(eq3cam, expected, rtol=1e-6, atol=1e-9)
    # record_state labels with the configured offset (not the camera yaw) and keeps p_speed.
    np.testing.assert_allclose(record_state(env, front, config).actions, expected,
                               rtol=1e-6, atol=1e-9)


def test_offset_is_its_own_setting(config):
    """Eq. 3cam uses data.side_steering_offset_deg, not camera.side_yaw_deg (the old coupling)."""
    old = load_config(["data.cameras=[front,left,right]", "data.side_steering_offset_deg=3.0",
                       "camera.side_yaw_deg=1.0"])
    env = make_env("train", old)
    env.place(_straight_s(env.track), 0.0, 0.0, 10.0)
    labels = record_state(env, (0.0, 10.0), old).actions
    np.testing.assert_allclose(np.degrees(labels[:, 0]), [0.0, -3.0, 3.0], atol=1e-4)
    np.testing.assert_allclose(labels[:, 1], [10.0, 6.0, 6.0])


@pytest.mark.parametrize("value", ["-0.5", "nan", "inf"])
def test_offset_must_be_finite_and_non_negative(value):
    with pytest.raises(UserInputError) as error:
        load_config([f"data.side_steering_offset_deg={value}"])
    message = str(error.value)
    assert "data.side_steering_offset_deg" in message and "\n" not in message


def test_learning_bench_seeds_option():
    """``--seeds 0,1,2`` of ``python -m sdagger_cli.tools.learning_bench --learning``
    (no training)."""
    from sdagger_cli.tools.learning_bench import main, parse_seeds

    assert parse_seeds("0,1,2") == [0, 1, 2] and parse_seeds("7") == [7]
    for bad in ("", "0,x", "1.5"):
        with pytest.raises(UserInputError, match="--seeds"):
            parse_seeds(bad)
    with pytest.raises(UserInputError, match="--seeds needs --learning"):
        main(["--seeds", "0"])
