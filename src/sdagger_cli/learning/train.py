"""Training (section Training): the regression heads on the fit split, then the class head.

Augmentation (section Data Preprocessing): when fitting the regression heads only, each image's
brightness is scaled by a factor drawn uniformly in [1 - b, 1 + b] with b = ``train.brightness``
(0.4), then clipped to [0, 1].

Class labels without leakage: the class label (Eq. multi-class) depends on the policy's own
error, so it cannot be computed on data the regression heads were fitted on (their error there
is optimistically small). As SafeDAgger trains its safety network on data the policy did not
fit, a held-out split (``train.class_holdout`` of the samples, as whole blocks of
``train.holdout_block`` consecutive samples so near-duplicate frames do not straddle the split)
is kept out of the regression fit, in every iteration (:func:`holdout_split`). After the fit,
the held-out samples are labelled with labels.trajectory_class(prediction, label, maneuver),
and the class head alone (trunk frozen) is trained on them with cross-entropy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch.nn import functional as F

from sdagger_cli.config.schema import Config
from sdagger_cli.data.samples import Samples
from sdagger_cli.labels import CLASS_NAMES, trajectory_class
from sdagger_cli.learning.model import MultiTaskNet, build_model, multitask_loss
from sdagger_cli.learning.policy import Normalisation, Policy, image_batch, resolve_device
from sdagger_cli.learning.precision import autocast, resolve_precision


@dataclass
class TrainResult:
    policy: Policy
    history: list[dict] = field(default_factory=list)
    class_history: list[dict] = field(default_factory=list)
    holdout_class_counts: dict[str, int] = field(default_factory=dict)
    train_samples_per_s: float = 0.0
    wall_s: float = 0.0


GOLDEN = 0.6180339887498949


def holdout_split(n: int, fraction: float, block: int) -> tuple[np.ndarray, np.ndarray]:
    """(fit, held-out) sample indices; held-out = whole blocks of ``block`` samples.

    Block b is held out iff frac(b * golden ratio) < ``fraction`` (a Weyl sequence: any first
    blocks hold out about ``fraction`` of them, evenly spread). A sample's side depends on its
    index alone, and D_i = D_{i-1} + D' keeps the old indices, so a held-out sample stays held
    out in every later iteration: a warm-started pi_i has never fitted the samples that label
    its class head. With one block only, nothing is held out.
    """
    blocks = np.arange(n) // block
    held = (blocks * GOLDEN) % 1.0 < fraction
    if held.all():
        held[:] = False
    return np.flatnonzero(~held), np.flatnonzero(held)


def batch_bounds(n: int, batch_size: int, last_batch: str = "merge") -> list[tuple[int, int]]:
    """The (start, stop) of each minibatch of an epoch over ``n`` shuffled samples.

    ``merge`` (protocol 3): a remainder of n mod batch_size samples joins the last full batch,
    so no update is taken on a handful of samples (with n = 32k + 4, the epoch's last step
    would otherwise average 4 gradients and, under NAdam, move as far as a full batch's);
    fewer than ``batch_size`` samples make one batch. ``keep`` (protocol 2 and before): the
    remainder is a batch of its own."""
    starts = list(range(0, n, batch_size))
    if last_batch == "merge" and len(starts) > 1 and n % batch_size:
        starts.pop()
    return list(zip(starts, [*starts[1:], n], strict=True))


def _batches(indices: np.ndarray, batch_size: int, generator: torch.Generator,
             last_batch: str = "merge"):
    order = indices[torch.randperm(len(indices), generator=generator).numpy()]
    for start, stop in batch_bounds(len(order), batch_size, last_batch):
        yield torch.from_numpy(order[start:stop])


def train_policy(
    samples: Samples,
    config: Config,
    generator: torch.Generator,
    init: Policy | None = None,
    progress=None,
    class_rows: np.ndarray | None = None,
) -> TrainResult:
    """Fit the regression heads on the fit split, then the class head on the held-out split.

    ``init`` warm-starts from a policy (keeping its normalisation); otherwise a fresh network
    is initialised from ``generator``. ``progress(phase, epoch, logs)`` is called per epoch.
    ``class_rows`` (sample indices): train the class head on these instead of the held-out
    split (LazyDAgger's classifier on D0 only); the regression heads still skip the held-out
    split.
    Forward passes run in ``train.precision`` (learning.precision); the weights, their
    gradients and NAdam's state stay float32 (autocast casts copies, never the parameters).
    """
    start_time = time.perf_counter()
    train = config.train
    device = resolve_device(train.device)
    precision = resolve_precision(train.precision, device)
    fit_idx, held_idx = holdout_split(len(samples), train.class_holdout, train.holdout_block)
    if init is None:
        norm = Normalisation.fit(samples.actions[fit_idx])
        roi_shape = samples.images.shape[1:3]
        model = build_model(config.model, generator, roi_shape)
    else:
        norm, model = init.norm, _clone(init)
    model = model.to(device).train()
    images = torch.from_numpy(samples.images)
    speeds = norm.speeds(samples.speeds, config.model.wheel_angle_input)
    target_steering, target_speed = norm.targets(samples.actions)

    regression = [p for name, p in model.named_parameters() if not name.startswith("class_head")]
    optimizer = torch.optim.NAdam(regression, lr=train.lr, betas=(train.beta1, train.beta2),
                                  foreach=True)
    history = []
    seen, busy = 0, 0.0
    for epoch in range(train.epochs):
        totals = torch.zeros(3)
        epoch_start = time.perf_counter()
        for idx in _batches(fit_idx, train.batch_size, generator, train.last_batch):
            x = image_batch(images[idx], device, train.brightness, generator)
            with autocast(precision, device):
                outputs = model(x, speeds[idx].to(device))
            losses = multitask_loss(
                outputs, target_steering[idx].to(device), target_speed[idx].to(device)
            )
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            optimizer.step()
            n = len(idx)
            totals += (
                torch.stack([losses["steering"], losses["speed"], losses["total"]]).detach().cpu()
                * n
            )
        busy += time.perf_counter() - epoch_start
        seen += len(fit_idx)
        mean = (totals / max(len(fit_idx), 1)).tolist()
        logs = {
            "epoch": epoch,
            "loss": mean[2],
            "steering_mae_rad": mean[0] * norm.steering_std,
            "speed_mae_ms": mean[1] * norm.speed_std,
        }
        history.append(logs)
        if progress:
            progress("regression", epoch, logs)

    policy = Policy(model, norm, config.model, config.to_dict(), device, precision=precision)
    policy.fit_loss = history[-1]["loss"] if history else None
    result = TrainResult(policy, history, train_samples_per_s=seen / max(busy, 1e-9))
    class_idx = held_idx if class_rows is None else np.asarray(class_rows, np.int64)
    if len(class_idx) and train.class_epochs:
        _train_class_head(result, samples.take(class_idx), config, generator, progress)
    model.eval()
    result.wall_s = time.perf_counter() - start_time
    return result


def _train_class_head(result: TrainResult, held: Samples, config: Config, generator, progress):
    """Label the held-out split with the fitted regression heads, then fit the class head."""
    policy, train = result.policy, config.train
    model, norm, device = policy.model, policy.norm, policy.device
    joint = _frozen_features(model, held, norm, device, train.batch_size, policy.precision)
    with torch.no_grad():
        steering, speed, _ = model.heads(joint, model.steering.in_features)
    predicted = np.stack(norm.undo(steering, speed), axis=1)
    classes = torch.from_numpy(trajectory_class(predicted, held.actions, held.classes,
                                                config.labels))
    counts = np.bincount(classes.numpy(), minlength=len(CLASS_NAMES)).tolist()
    result.holdout_class_counts = dict(zip(CLASS_NAMES, counts, strict=True))
    optimizer = torch.optim.NAdam(
        model.class_head.parameters(), lr=train.class_lr, betas=(train.beta1, train.beta2),
        foreach=True,
    )
    model.train()
    for epoch in range(train.class_epochs):
        total = 0.0
        for idx in _batches(np.arange(len(held)), train.batch_size, generator,
                            train.last_batch):
            # fp32 (no autocast): the class head is small, and its softmax's probabilities
            # near 0 and 1 decide P(unsafe) > 0.5, where bf16 would round them.
            loss = F.cross_entropy(model.class_head(joint[idx]), classes[idx].to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(idx)
        logs = {"epoch": epoch, "class_loss": total / len(held)}
        result.class_history.append(logs)
        if progress:
            progress("class", epoch, logs)
    model.eval()


def fit_class_loss(policy: Policy, samples: Samples, classes: torch.Tensor, batch_size: int,
                   generator: torch.Generator, epochs: int, lr: float,
                   last_batch: str = "merge") -> None:
    """Train ``policy``'s whole network, trunk included, in place on the class loss alone
    (cross-entropy against ``classes``; fp32, no augmentation, NAdam at ``lr``, batches as
    :func:`_batches` draws them) for ``epochs``: a dedicated safety network
    (algorithms.detector)."""
    model, device = policy.model, policy.device
    images = torch.from_numpy(samples.images)
    speeds = policy.norm.speeds(samples.speeds, model.wheel_angle_input)
    optimizer = torch.optim.NAdam(model.parameters(), lr=lr, foreach=True)
    model.train()
    for _ in range(epochs):
        for idx in _batches(np.arange(len(samples)), batch_size, generator, last_batch):
            joint = model.features(image_batch(images[idx], device), speeds[idx].to(device))
            loss = F.cross_entropy(model.class_head(joint), classes[idx].to(device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
    model.eval()


@torch.no_grad()
def _frozen_features(model: MultiTaskNet, held: Samples, norm: Normalisation,
                     device: torch.device, batch_size: int,
                     precision: str = "fp32") -> torch.Tensor:
    """The frozen trunk's [visual, speed] features of the held-out split, computed once: they
    give the regression heads' predictions (the class labels) and the class head's inputs for
    all its epochs (no augmentation, as at inference), in ``precision`` as at inference and
    returned as float32."""
    model.eval()
    images = torch.from_numpy(held.images)
    speeds = norm.speeds(held.speeds, model.wheel_angle_input)
    with autocast(precision, device):
        chunks = [
            model.features(image_batch(images[i : i + 4 * batch_size], device),
                           speeds[i : i + 4 * batch_size].to(device))
            for i in range(0, len(held), 4 * batch_size)
        ]
    return torch.cat(chunks).float()


def _clone(policy: Policy) -> MultiTaskNet:
    model = MultiTaskNet(policy.model_config, policy.model.roi_shape)
    model = model.to(memory_format=torch.channels_last)
    model.load_state_dict(policy.model.state_dict())
    return model


def untrained_policy(config: Config, generator: torch.Generator, samples: Samples) -> Policy:
    """A freshly initialised network with the data's normalisation (the 'untrained' baseline)."""
    model = build_model(config.model, generator, samples.images.shape[1:3])
    device = resolve_device(config.train.device)
    norm = Normalisation.fit(samples.actions)
    return Policy(model, norm, config.model, config.to_dict(), device,
                  precision=resolve_precision(config.train.precision, device))
