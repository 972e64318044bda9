"""Learning core: dataset, network, training, checkpoints, evaluation, BC."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from sdagger_cli.config.load import load_config
from sdagger_cli.data.collect import collect_expert_data
from sdagger_cli.data.samples import Samples, camera_labels, record_state
from sdagger_cli.data.store import Dataset
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES
from sdagger_cli.learning.checkpoint import load_checkpoint, save_checkpoint
from sdagger_cli.learning.evaluate import (
    class_statistics,
    detector_metrics,
    evaluate_closed_loop,
    lap_test,
    validation_report,
)
from sdagger_cli.learning.model import build_model, conv_feature_shape, multitask_loss
from sdagger_cli.learning.policy import EnsemblePolicy, PolicyOutput, fit_loss, image_batch
from sdagger_cli.learning.train import holdout_split, train_policy, untrained_policy
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env

TINY = [
    "data.d0_samples=120",
    "data.episode_steps=60",
    "data.cameras=[front,left,right]",
    "train.epochs=2",
    "train.class_epochs=1",
    "train.holdout_block=12",
    "train.device=cpu",
    "eval.samples=60",
]


@pytest.fixture(scope="module")
def config():
    return load_config(TINY)


@pytest.fixture(scope="module")
def data(config):
    return collect_expert_data(config, 120, np.random.default_rng(0))


@pytest.fixture(scope="module")
def trained(config, data):
    return train_policy(data, config, torch.Generator().manual_seed(0))


def test_dataset_fields_and_determinism(config, data):
    assert len(data) == 120
    assert data.images.shape == (120, 59, 255, 3) and data.images.dtype == np.uint8
    assert data.speeds.shape == (120, config.env.speed_history)
    assert data.actions.shape == (120, 2) and data.classes.min() >= 1
    assert set(np.unique(data.camera)) == {0, 1, 2}
    again = collect_expert_data(config, 120, np.random.default_rng(0))
    for name in ("images", "speeds", "actions", "s", "lateral"):
        assert np.array_equal(getattr(data, name), getattr(again, name))


def test_camera_labels_eq_3cam(config):
    gamma = math.radians(config.camera.side_yaw_deg)
    labels = camera_labels((0.01, 12.0), ("front", "left", "right"), gamma, 4.0)
    np.testing.assert_allclose(
        labels, [[0.01, 12.0], [0.01 - gamma, 8.0], [0.01 + gamma, 8.0]], rtol=1e-6
    )
    assert camera_labels((0.0, 2.0), ("left",), gamma, 4.0)[0, 1] == 0.0


def test_side_camera_correction_has_the_experts_sign(config):
    """The left camera sees the road as a car yawed left would: the expert then steers right."""
    env = make_env("train", config)
    expert = Expert(env.track, config.expert)
    gamma = math.radians(config.camera.side_yaw_deg)
    env.place(10.0, 0.0, 0.0, 10.0)
    straight = expert.act(env.state)[0]
    env.place(10.0, 0.0, gamma, 10.0)
    yawed_left = expert.act(env.state)[0]
    left_label = camera_labels((straight, 10.0), ("left",), gamma, 4.0)[0, 0]
    assert np.sign(yawed_left - straight) == np.sign(left_label - straight) == -1


def test_expert_view_labels_are_the_experts_action_at_the_yawed_pose(config):
    cfg = dataclasses.replace(
        config, data=dataclasses.replace(config.data, side_camera_labels="expert")
    )
    env = make_env("train", cfg)
    expert = Expert(env.track, cfg.expert)
    gamma = math.radians(cfg.camera.side_yaw_deg)
    env.place(10.0, 0.3, 0.0, 10.0)
    centre = expert.act(env.state)
    samples = record_state(env, centre, cfg)
    env.place(10.0, 0.3, gamma, 10.0)
    yawed_left = expert.act(env.state)
    env.place(10.0, 0.3, -gamma, 10.0)
    yawed_right = expert.act(env.state)
    np.testing.assert_allclose(samples.actions, [centre, yawed_left, yawed_right], rtol=1e-5)
    assert samples.actions[1, 0] < centre[0] < samples.actions[2, 0]


def test_record_state_one_sample_per_camera(config):
    env = make_env("train", config)
    env.place(30.0, 0.5, 0.0, 9.0)
    samples = record_state(env, (0.02, 11.0), config)
    assert len(samples) == 3 and samples.images.shape == (3, 59, 255, 3)
    assert not np.array_equal(samples.images[1], samples.images[2])
    np.testing.assert_allclose(samples.s, env.state.s, rtol=1e-6)
    np.testing.assert_allclose(samples.speeds[0], 9.0)


def test_dataset_appends_without_rewriting(tmp_path, data):
    store = Dataset(tmp_path)
    store.append(data.take(slice(0, 60)), "d0")
    first = (tmp_path / "shard_00000.npz").read_bytes()
    store.append(data.take(slice(60, 90)), "round_1")
    assert (tmp_path / "shard_00000.npz").read_bytes() == first
    index = json.loads((tmp_path / "index.json").read_text())
    assert [s["samples"] for s in index["shards"]] == [60, 30]
    reopened = Dataset(tmp_path)
    assert len(reopened) == 90 and reopened.rounds == ["d0", "round_1"]
    assert np.array_equal(reopened.samples.images, data.images[:90])


def test_shapes_and_losses(config):
    model = build_model(config.model, torch.Generator().manual_seed(0))
    images = torch.rand(4, 3, 59, 255)
    steering, speed, logits = model(images, torch.zeros(4, config.env.speed_history))
    assert steering.shape == (4,) and speed.shape == (4,) and logits.shape == (4, len(CLASS_NAMES))
    losses = multitask_loss(
        (torch.tensor([1.0, -1.0]), torch.tensor([0.0, 2.0]), torch.zeros(2, 7)),
        torch.tensor([0.0, 0.0]),
        torch.tensor([1.0, 1.0]),
        torch.tensor([0, 3]),
    )
    assert losses["steering"].item() == pytest.approx(1.0)
    assert losses["speed"].item() == pytest.approx(1.0)
    assert losses["class"].item() == pytest.approx(math.log(7))
    assert losses["total"].item() == pytest.approx(2 + math.log(7))


@pytest.mark.parametrize("preset", ["default", "paper", "smoke"])
@pytest.mark.parametrize("roi", [(59, 255), (60, 256), (73, 301)])
def test_conv_feature_shape_is_what_the_convolutions_compute(preset, roi):
    """The arithmetic that sizes visual_fc (no forward pass) against the convolutions run on
    an image of the ROI, for each preset's network and ROIs with uneven remainders."""
    cfg = load_config([f"experiment={preset}"]).model
    model = build_model(cfg, torch.Generator().manual_seed(0), roi)
    feature_map = model.conv[:-1](torch.zeros(1, 3, *roi))  # without the Flatten
    assert conv_feature_shape(cfg, roi) == tuple(feature_map.shape[2:])
    assert model.visual_fc[0].in_features == feature_map[0].numel()


def test_a_kernel_larger_than_its_feature_map_is_refused_as_the_convolution_refuses_it():
    """Smoke's 7 x 11 kernel at stride 4 x 8, then 5 x 5: a 27 x 71 image leaves 6 x 8, then
    1 x 2; an 11 x 51 image leaves 2 x 6, too small for the 5 x 5 kernel, which the
    convolution itself refuses too."""
    cfg = load_config(["experiment=smoke"]).model
    assert conv_feature_shape(cfg, (27, 71)) == (1, 2)
    with pytest.raises(ValueError, match="a 5 x 5 kernel on a 2 x 6 map"):
        conv_feature_shape(cfg, (11, 51))
    convolutions = build_model(cfg, torch.Generator().manual_seed(0), (27, 71)).conv
    with pytest.raises(RuntimeError):
        convolutions(torch.zeros(1, 3, 11, 51))


def test_augmentation_only_with_a_generator():
    images = torch.full((3, 59, 255, 3), 128, dtype=torch.uint8)
    plain = image_batch(images, torch.device("cpu"), brightness=0.4)
    assert torch.equal(plain, torch.full((3, 3, 59, 255), 128 / 255))
    augmented = image_batch(images, torch.device("cpu"), 0.4, torch.Generator().manual_seed(0))
    assert not torch.equal(augmented, plain)
    factors = augmented[:, 0, 0, 0] / plain[:, 0, 0, 0]
    assert torch.all((factors >= 0.6 - 1e-6) & (factors <= 1.4 + 1e-6))


def test_policy_inference_is_deterministic_and_unaugmented(trained, data):
    policy = trained.policy
    first = policy.act(data.images[:5], data.speeds[:5])
    second = policy.act(data.images[:5], data.speeds[:5])
    assert np.array_equal(first.actions, second.actions)
    one = policy.act(data.images[0], data.speeds[0])
    assert isinstance(one, PolicyOutput) and one.class_probs.shape == (1, 7)
    np.testing.assert_allclose(one.class_probs.sum(), 1.0, rtol=1e-6)  # a float32 softmax
    np.testing.assert_allclose(one.actions[0], first.actions[0], rtol=1e-5, atol=1e-6)


def test_tiny_training_loss_falls(config, data):
    quick = load_config([*TINY, "train.epochs=6", "train.class_holdout=0"])
    result = train_policy(data, quick, torch.Generator().manual_seed(1))
    losses = [h["loss"] for h in result.history]
    assert losses[-1] < 0.8 * losses[0]
    again = train_policy(data, quick, torch.Generator().manual_seed(1))
    assert [h["loss"] for h in again.history] == losses


def test_fit_loss_is_the_last_epochs_training_loss_and_an_ensemble_averages_it(
        config, data, tmp_path):
    """learning.policy.fit_loss, iterations.csv's fit_loss: a longer fit of the same data
    ends lower; an ensemble gives its members' mean; a loaded policy was not fitted here."""
    longer = train_policy(data, load_config([*TINY, "train.epochs=6", "train.class_holdout=0"]),
                          torch.Generator().manual_seed(1))
    shorter = train_policy(data, load_config([*TINY, "train.epochs=1", "train.class_holdout=0"]),
                           torch.Generator().manual_seed(1))
    assert fit_loss(longer.policy) == longer.history[-1]["loss"]
    assert fit_loss(longer.policy) < 0.9 * fit_loss(shorter.policy)
    both = EnsemblePolicy([longer.policy, shorter.policy], config.labels)
    assert fit_loss(both) == pytest.approx((longer.history[-1]["loss"]
                                            + shorter.history[-1]["loss"]) / 2)
    save_checkpoint(longer.policy, tmp_path / "policy.pt")
    loaded = load_checkpoint(tmp_path / "policy.pt", device="cpu")
    assert fit_loss(loaded) is None
    assert fit_loss(EnsemblePolicy([longer.policy, loaded], config.labels)) is None


def test_class_head_trained_on_held_out_split(trained):
    assert sum(trained.holdout_class_counts.values()) > 0
    assert len(trained.class_history) == 1


def test_holdout_split_uses_whole_blocks():
    fit, held = holdout_split(100, 0.3, 10)
    assert len(np.intersect1d(fit, held)) == 0 and len(fit) + len(held) == 100
    assert len(held) == 30 and set(np.bincount(held // 10)[np.unique(held // 10)]) == {10}
    fit, held = holdout_split(2800, 0.2, 60)  # the paper preset's D0: 47 blocks
    assert len(np.unique(held // 60)) in (9, 10)  # 0.2 x 47 = 9.4
    assert holdout_split(50, 0.2, 60)[1].size == 0  # one block: nothing to hold out


def test_holdout_split_keeps_each_sample_on_its_side_as_the_dataset_grows():
    """D_i = D_{i-1} + D': a held-out sample of D_{i-1} is held out of D_i's fit too, so a
    warm-started pi_i never fitted the samples that label its class head."""
    before_fit, before_held = holdout_split(2800, 0.2, 60)
    after_fit, after_held = holdout_split(2800 + 3 * 320, 0.2, 60)
    np.testing.assert_array_equal(after_held[after_held < 2800], before_held)
    np.testing.assert_array_equal(after_fit[after_fit < 2800], before_fit)
    assert 0.17 < len(after_held) / (2800 + 3 * 320) < 0.23


def test_checkpoint_round_trip(tmp_path, trained, data):
    path = tmp_path / "policy.pt"
    save_checkpoint(trained.policy, path, {"note": "test"})
    loaded = load_checkpoint(path, device="cpu")
    before = trained.policy.act(data.images[:8], data.speeds[:8])
    after = loaded.act(data.images[:8], data.speeds[:8])
    assert np.array_equal(before.actions, after.actions)
    assert np.array_equal(before.class_probs, after.class_probs)
    payload = torch.load(path, weights_only=True)
    assert payload["meta"] == {"note": "test"} and "torch" in payload["versions"]
    assert payload["config"]["train"]["epochs"] == 2
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(UserInputError):
        load_checkpoint(tmp_path / "bad.pt")
    with pytest.raises(UserInputError):
        load_checkpoint(tmp_path / "missing.pt")


def test_weakness_coefficient_hand_made():
    """Eq. class_weak over maneuver classes: a class holds all its samples, safe or not."""
    l2 = np.array([1.0, 2.0, 3.0, 10.0, 0.2, 0.4])
    maneuver = np.array([1, 1, 1, 1, 5, 5])  # four LL samples, two LS
    unsafe = l2 > 0.5
    stats = class_statistics(l2, maneuver, unsafe)
    ll = stats["LL"]
    assert ll["count"] == 4 and ll["mean_l2"] == pytest.approx(4.0)
    assert ll["sigma"] == pytest.approx(math.sqrt(12.5))
    assert ll["n_within"] == 3 and ll["weakness"] == pytest.approx(3 / 4 * 4.0)
    assert stats["LS"]["count"] == 2 and stats["LS"]["weakness"] == pytest.approx(0.3)
    assert stats["safe"]["count"] == 2 and stats["safe"]["weakness"] == pytest.approx(0.3)
    assert stats["HR"] == {
        "count": 0,
        "mean_l2": None,
        "sigma": None,
        "n_within": 0,
        "weakness": 0.0,
    }


def test_one_stray_unsafe_sample_does_not_make_its_maneuver_weak():
    """The issue's case: 99 safe LS samples at l2 0.1 and one unsafe at 0.8, against a turn
    class HL of 200 samples at l2 0.45 and 0.55. Over maneuver classes LS stays weak
    (c = 99/100 * 0.107 = 0.106) and HL dominates (c = 0.5); grouping by trajectory class
    would have made LS's lone sample (0.8) outrank HL's unsafe ones (0.55)."""
    l2 = np.array([0.1] * 99 + [0.8] + [0.45] * 100 + [0.55] * 100)
    maneuver = np.array([5] * 100 + [2] * 200)
    stats = class_statistics(l2, maneuver, l2 > 0.5)
    mu = (99 * 0.1 + 0.8) / 100
    sigma = float(np.std(l2[:100]))
    within = int(np.sum(np.abs(l2[:100] - mu) <= sigma))
    assert within == 99 and stats["LS"]["weakness"] == pytest.approx(within / 100 * mu)
    assert stats["HL"]["weakness"] == pytest.approx(0.5)
    assert stats["HL"]["weakness"] > stats["LS"]["weakness"]
    assert stats["safe"]["count"] == 199 and stats["LS"]["count"] == 100


def test_detector_metrics_on_a_constructed_case():
    """Precision and recall of P(unsafe) > 0.5 and the AUROC, counted by hand."""
    p_unsafe = np.array([0.9, 0.6, 0.4, 0.2, 0.7, 0.1, 0.3, 0.55])
    unsafe = np.array([True, True, True, True, False, False, False, False])
    out = detector_metrics(p_unsafe, unsafe)
    # flagged: 0.9, 0.6, 0.7, 0.55 -> 2 of 4 truly unsafe; 2 of the 4 unsafe are flagged
    assert out.precision == 0.5 and out.recall == 0.5 and out.flagged_share == 0.5
    pairs = [(u, s) for u in p_unsafe[unsafe] for s in p_unsafe[~unsafe]]
    assert out.auroc == pytest.approx(np.mean([u > s for u, s in pairs]))  # 10/16
    assert out.auroc == pytest.approx(10 / 16)
    ties = detector_metrics(np.array([0.5, 0.5]), np.array([True, False]))
    assert ties.auroc == 0.5 and ties.precision is None and ties.recall == 0.0
    assert detector_metrics(np.array([0.9]), np.array([True])).auroc is None


def test_validation_report(trained, data, config):
    report = validation_report(trained.policy, data, config.labels)
    assert report["samples"] == len(data)
    maneuvers = [c["count"] for name, c in report["per_class"].items() if name != "safe"]
    assert sum(maneuvers) == len(data)  # every sample is in its maneuver class
    unsafe = 1.0 - report["per_class"]["safe"]["count"] / len(data)
    assert report["unsafe_share"] == pytest.approx(unsafe)


class ConstantPolicy:
    """Stub with the Policy interface: the same action everywhere."""

    device = torch.device("cpu")

    def __init__(self, steering, speed):
        self.action = (steering, speed)

    def act(self, frames, speeds):
        n = len(frames)
        return PolicyOutput(
            np.full(n, self.action[0]), np.full(n, self.action[1]), np.full((n, 7), 1 / 7)
        )


def test_evaluation_counts(config):
    circling = evaluate_closed_loop(
        ConstantPolicy(0.2, 10.0), config, np.random.default_rng(0), samples=90
    )
    assert circling.samples == 90
    assert sum(c["count"] for n, c in circling.per_class.items() if n != "safe") == 90
    assert circling.offroad_events > 0 and circling.full_laps == 0
    assert circling.offroad_per_km == pytest.approx(
        circling.offroad_events / (circling.distance_m / 1000)
    )
    parked = evaluate_closed_loop(
        ConstantPolicy(0.0, 0.0), config, np.random.default_rng(0), samples=40
    )
    assert parked.offroad_events == 0 and parked.per_class["safe"]["count"] == 0
    lap = lap_test(ConstantPolicy(0.2, 10.0), config)
    assert lap["left_road"] and not lap["full_lap"]
    same = evaluate_closed_loop(
        ConstantPolicy(0.2, 10.0), config, np.random.default_rng(0), samples=90
    )
    assert same.mean_l2 == circling.mean_l2 and same.distance_m == circling.distance_m


def test_untrained_policy_has_data_normalisation(config, data):
    policy = untrained_policy(config, torch.Generator().manual_seed(0), data)
    assert policy.norm.speed_mean == pytest.approx(float(data.actions[:, 1].mean()), rel=1e-5)


def test_samples_concat_and_take(data):
    joined = Samples.concat([data.take(slice(0, 10)), data.take(slice(10, 20))])
    assert np.array_equal(joined.actions, data.actions[:20])


@pytest.mark.slow
def test_bc_on_d0_learns_to_drive():
    """Honest thresholds of the learning check (README): BC on D0 far below an untrained net."""
    from sdagger_cli.tools.learning_bench import check_learning

    out = check_learning(load_config([]))
    assert out["trained_mean_l2"] < 0.6 * out["untrained_mean_l2"]
    assert out["full_lap"] and out["trained"]["offroad_events"] == 0


def test_paper_training_values_are_a_config():
    paper = load_config(["train=paper"]).train
    assert (paper.lr, paper.beta1, paper.batch_size, paper.epochs) == (1e-5, 0.99, 32, 10)
    with pytest.raises(UserInputError):
        load_config(["train.class_holdout=1.5"])


def test_learned_driver_drives_the_env(trained, config):
    from sdagger_cli.sim.env import TrackEnv
    from sdagger_cli.sim.fleet import Fleet
    from sdagger_cli.tools.drive import LearnedDriver

    env = TrackEnv("train", config)
    env.reset(seed=0)
    actions = LearnedDriver(trained.policy).act(Fleet([env]))
    assert actions.shape == (1, 2) and np.isfinite(actions).all()


# ------------------------------------------------------------------------------ FLOPs


def _forward_flops(model, images, speeds) -> dict[str, int]:
    """Per module name, 2 x multiply-adds of one sample's forward pass through each Conv2d
    and Linear (shapes from forward hooks)."""
    flops, hooks = {}, []
    for name, module in model.named_modules():
        if isinstance(module, torch.nn.Conv2d):
            def conv(m, _, out, name=name):
                kh, kw = m.kernel_size
                flops[name] = 2 * m.in_channels * kh * kw * m.out_channels * out[0].numel() \
                    // m.out_channels
            hooks.append(module.register_forward_hook(conv))
        elif isinstance(module, torch.nn.Linear):
            def linear(m, _, out, name=name):
                flops[name] = 2 * m.in_features * m.out_features
            hooks.append(module.register_forward_hook(linear))
    with torch.no_grad():
        model(images[:1], speeds[:1])
    for hook in hooks:
        hook.remove()
    return flops


@pytest.mark.parametrize("preset", ["smoke", "default"])
def test_train_flops_per_sample_is_three_forwards_less_what_needs_no_gradient(preset):
    """Backward costs two forwards (input and weight gradients) for every layer, except the
    first convolution (its input needs no gradient) and the class head (not in the regression
    loss): so the counter's forward-plus-backward equals 3 F - F(conv 0) - 2 F(class head)."""
    from sdagger_cli.tools.learning_bench import train_flops_per_sample

    config = load_config([f"experiment={preset}"])
    model = build_model(config.model, torch.Generator().manual_seed(0))
    images = torch.rand(1, 3, 59, 255).contiguous(memory_format=torch.channels_last)
    per_layer = _forward_flops(model, images, torch.zeros(1, config.env.speed_history))
    forward = sum(per_layer.values())
    class_head = sum(v for k, v in per_layer.items() if k.startswith("class_head"))
    assert train_flops_per_sample(config) == 3 * forward - per_layer["conv.0"] - 2 * class_head


# ------------------------------------------------------------------ the last partial batch


def _update_sizes(monkeypatch, samples, config) -> tuple[list[int], list[int]]:
    """The sample count of every regression and class-head update of one train_policy."""
    from torch.nn import functional

    import sdagger_cli.learning.train as train_module

    regression, classes = [], []
    loss, cross_entropy = train_module.multitask_loss, functional.cross_entropy

    def counted_loss(outputs, steering, speed):
        regression.append(len(steering))
        return loss(outputs, steering, speed)

    def counted_cross_entropy(logits, target, *args, **kwargs):
        classes.append(len(target))
        return cross_entropy(logits, target, *args, **kwargs)

    monkeypatch.setattr(train_module, "multitask_loss", counted_loss)
    monkeypatch.setattr(functional, "cross_entropy", counted_cross_entropy)
    train_policy(samples, config, torch.Generator().manual_seed(0))
    monkeypatch.undo()
    return regression, classes


def test_no_update_is_taken_on_an_epochs_few_sample_remainder(monkeypatch, data):
    """Protocol 3 (train.last_batch=merge, the default): with a fit split of 32k + 4 samples,
    every update averages at least a batch's samples and each epoch sees each sample once; the
    v2 setting (keep) ends every epoch on the 4."""
    config = load_config([*TINY, "train.batch_size=8", "train.class_epochs=2"])
    n = next(k for k in range(40, len(data)) if len(holdout_split(
        k, config.train.class_holdout, config.train.holdout_block)[0]) % 8 == 4)
    samples = data.take(np.arange(n))
    fit, held = (len(part) for part in holdout_split(n, config.train.class_holdout,
                                                     config.train.holdout_block))
    assert fit % 8 == 4 and held > 8
    regression, classes = _update_sizes(monkeypatch, samples, config)
    assert min(regression) >= 8 and min(classes) >= 8
    assert sum(regression) == config.train.epochs * fit
    assert sum(classes) == config.train.class_epochs * held
    keep = dataclasses.replace(config, train=dataclasses.replace(config.train, last_batch="keep"))
    regression, _ = _update_sizes(monkeypatch, samples, keep)
    assert regression.count(4) == config.train.epochs


@pytest.mark.parametrize("n, size", [(1, 32), (31, 32), (32, 32), (36, 32), (100, 32),
                                     (64, 32), (3204, 32)])
def test_batch_bounds_cover_every_sample_once(n, size):
    from sdagger_cli.learning.train import batch_bounds

    for rule in ("merge", "keep"):
        bounds = batch_bounds(n, size, rule)
        covered = np.concatenate([np.arange(a, b) for a, b in bounds])
        np.testing.assert_array_equal(covered, np.arange(n))
    merged = [b - a for a, b in batch_bounds(n, size, "merge")]
    assert len(merged) == max(1, n // size)
    assert n < size or min(merged) >= size
    assert max(merged) < 2 * size
    assert [b - a for a, b in batch_bounds(n, size, "keep")] == [
        min(size, n - start) for start in range(0, n, size)]


def _same_weights(a, b) -> bool:
    x, y = a.model.state_dict(), b.model.state_dict()
    return x.keys() == y.keys() and all(torch.equal(x[k], y[k]) for k in x)


def test_any_algorithm_takes_an_ensemble_learner_bagged_alike_in_any_worker_count(
        config, data, trained):
    """algo.members / algo.bootstrap (algorithms.base.LearnerParams) on DAgger: the initial
    learner is pi_0 and K - 1 members, every fit refits all K, and a bagged fit is the same
    whether the members train here or in two worker processes; bagging changes what they fit.
    Without the option the learner is pi_0 itself."""
    from sdagger_cli.algorithms import get_algorithm
    from sdagger_cli.config.load import parse_params
    from sdagger_cli.learning.members import member_seeds, train_members
    from sdagger_cli.learning.policy import EnsemblePolicy

    dagger = get_algorithm("dagger")
    algo = dagger(config, parse_params(dagger.Params, {"members": 3, "bootstrap": True},
                                       "dagger"))
    pi0 = trained.policy
    start = algo.initial_learner(pi0, data, torch.Generator().manual_seed(1))
    assert isinstance(start, EnsemblePolicy) and len(start.members) == 3
    assert start.members[0] is pi0 and algo.relative_cost() == 3.0
    fitted = algo.fit(data, torch.Generator().manual_seed(2), start, 1)
    assert isinstance(fitted, EnsemblePolicy) and len(fitted.members) == 3
    seeds = member_seeds(torch.Generator().manual_seed(2), 3)
    apart = train_members(data, algo.config_for(1), seeds, start.members, workers=2,
                          bootstrap=True)
    assert all(_same_weights(a, b) for a, b in zip(fitted.members, apart, strict=True))
    unbagged = train_members(data, algo.config_for(1), seeds, start.members, workers=1)
    assert not any(_same_weights(a, b) for a, b in zip(fitted.members, unbagged, strict=True))
    plain = dagger(config, parse_params(dagger.Params, {}, "dagger"))
    assert plain.initial_learner(pi0, data, torch.Generator().manual_seed(1)) is pi0
    assert plain.relative_cost() == 1.0
