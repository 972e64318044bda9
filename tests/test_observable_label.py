"""An observable label, as two named variants one override away.

a. ``model.wheel_angle_input``: the previous executed steering command beside the speed
   profile, from the env through Samples and the network to every act, recorded in checkpoints.
b. ``expert.heading_feedback=body``: the expert's heading feedback on the body heading, so its
   label no longer holds the slip of the current wheel angle.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from sdagger_cli.config.load import load_config, recorded_config
from sdagger_cli.data.collect import collect_expert_data
from sdagger_cli.data.samples import profile_length, record_state
from sdagger_cli.errors import UserInputError
from sdagger_cli.learning.checkpoint import load_learner, save_checkpoint
from sdagger_cli.learning.model import build_model
from sdagger_cli.learning.policy import Normalisation
from sdagger_cli.learning.train import train_policy
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import Fleet, make_env

TINY = ["data.d0_samples=60", "data.episode_steps=30", "train.epochs=1", "train.class_epochs=1",
        "train.holdout_block=12", "train.device=cpu", "eval.samples=20"]
WHEEL = ["model.wheel_angle_input=true"]


def test_the_defaults_are_todays_protocol_and_a_record_without_the_keys_is_them():
    config = load_config([])
    assert config.expert.heading_feedback == "course"
    assert config.model.wheel_angle_input is False
    flat = recorded_config({"expert": {"k_heading": 0.25}, "model": {"head_fc": 32}})
    assert flat["expert.heading_feedback"] == "course"
    assert flat["model.wheel_angle_input"] is False


def test_a_bad_heading_feedback_is_one_line_naming_the_field():
    with pytest.raises(UserInputError, match="expert.heading_feedback must be course or body"):
        load_config(["expert.heading_feedback=wheel"])


def test_body_feedback_drops_exactly_the_slip_term():
    """Course feedback corrects heading + slip; body feedback the heading alone: the two
    commands differ by k_heading * slip and agree when the wheel is straight."""
    course_cfg, body_cfg = load_config([]), load_config(["expert.heading_feedback=body"])
    env = make_env("train", course_cfg)
    env.place(40.0, 0.3, 0.02, 10.0)
    assert env.state.course == env.state.heading  # placed: wheel straight
    assert Expert(env.track, course_cfg.expert).act(env.state) == \
        Expert(env.track, body_cfg.expert).act(env.state)
    env.step([0.05, 10.0])
    state = env.state
    slip = state.course - state.heading
    assert slip != 0.0
    course = Expert(env.track, course_cfg.expert).act(state)
    body = Expert(env.track, body_cfg.expert).act(state)
    assert body[1] == course[1]
    assert body[0] - course[0] == pytest.approx(course_cfg.expert.k_heading * slip, abs=1e-12)


def test_the_policy_profile_carries_the_executed_command_only_under_the_variant():
    default, wheel = load_config([]), load_config(WHEEL)
    for config in (default, wheel):
        env = make_env("train", config)
        env.place(10.0, 0.0, 0.0, 10.0)
        assert env.executed_steering == 0.0
        command = 0.6 * env.max_steering
        env.step([command, 10.0])
        assert env.executed_steering == pytest.approx(command, rel=1e-9)
        env.step([10 * env.max_steering, 10.0])  # clipped: the executed command is the limit
        assert env.executed_steering == pytest.approx(env.max_steering, rel=1e-9)
        profile = env.policy_profile
        assert len(profile) == profile_length(config)
        np.testing.assert_array_equal(profile[:config.env.speed_history], env.speed_profile)
    assert profile_length(default) == default.env.speed_history
    assert profile[-1] == np.float32(env.executed_steering)
    frames, speeds = Fleet([env]).observe()
    np.testing.assert_array_equal(speeds[0], profile)
    samples = record_state(env, (0.0, 10.0), wheel)
    assert samples.speeds.shape == (len(wheel.data.cameras), profile_length(wheel))


def test_the_network_adds_one_input_to_the_three_heads_and_steering_reads_it():
    default, wheel = load_config([]), load_config(WHEEL)
    base = build_model(default.model, torch.Generator().manual_seed(0))
    model = build_model(wheel.model, torch.Generator().manual_seed(0)).eval()
    count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
    assert count(model) - count(base) == 1 + 2 * wheel.model.head_fc
    images = torch.rand(2, 3, 59, 255).contiguous(memory_format=torch.channels_last)
    speeds = torch.zeros(2, profile_length(wheel))
    speeds[1, -1] = 3.0
    with torch.no_grad():
        steering, _, _ = model(images[:1].expand(2, -1, -1, -1), speeds)
    weight = float(model.steering.weight[0, -1].detach())
    assert float(steering[1] - steering[0]) == pytest.approx(3.0 * weight, abs=1e-5)


def test_the_steering_column_is_standardised_as_the_steering_target():
    norm = Normalisation(0.01, 0.02, 10.0, 2.0)
    row = np.array([[10.0, 12.0, 0.05]], np.float32)
    plain = norm.speeds(row)
    assert torch.equal(plain, (torch.as_tensor(row) - 10.0) / 2.0)
    mixed = norm.speeds(row, steering_column=True)
    assert torch.equal(mixed[:, :2], plain[:, :2])
    assert float(mixed[0, 2]) == pytest.approx((0.05 - 0.01) / 0.02, rel=1e-6)


def test_a_checkpoint_records_the_variant_and_a_mismatched_config_is_refused(tmp_path):
    config = load_config(TINY + WHEEL)
    d0 = collect_expert_data(config, config.data.d0_samples, np.random.default_rng(0))
    assert d0.speeds.shape[1] == profile_length(config)
    policy = train_policy(d0, config, torch.Generator().manual_seed(0)).policy
    fleet = Fleet.on_track("train", config, 2, np.random.default_rng(1))
    assert policy.act(*fleet.observe()).actions.shape == (2, 2)
    path = tmp_path / "pi.pt"
    save_checkpoint(policy, path)
    loaded = load_learner(path, config)
    assert loaded.model_config.wheel_angle_input is True
    np.testing.assert_array_equal(loaded.predict(d0).steering, policy.predict(d0).steering)
    with pytest.raises(UserInputError, match="model.wheel_angle_input=true"):
        load_learner(path, dataclasses.replace(config, model=load_config([]).model))
