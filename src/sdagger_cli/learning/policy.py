"""The learner at inference: :class:`Policy` (one network and its normalisation),
:class:`EnsemblePolicy` (K policies acting as one) and the :class:`Learner` protocol both meet.

Preprocessing (section Data Preprocessing): the stored ROI is divided by 255. Steering and speed
targets (and the speed profile input) are standardised with the fitted data's mean and std
(:class:`Normalisation`), stored in the checkpoint and undone here.
"""

from __future__ import annotations

import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from sdagger_cli.config.schema import ModelConfig
from sdagger_cli.config.world import LabelsConfig
from sdagger_cli.data.samples import Samples
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import action_scale
from sdagger_cli.learning.cuda import pin_numerics
from sdagger_cli.learning.model import MultiTaskNet
from sdagger_cli.learning.precision import (
    autocast,
    cap_came_too_late,
    cpu_flags,
    onednn_isa_cap,
    resolve_precision,
)


def resolve_device(name: str = "auto") -> torch.device:
    """``train.device`` as a torch device: ``auto`` is CUDA when available, else CPU; a CUDA
    device this machine does not have is one UserInputError line (called before any work).
    A CUDA device has its numerics pinned (learning.cuda.pin_numerics) before it is returned,
    so before its first kernel."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda"):
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = int(name.partition(":")[2] or 0)
        if index >= count:
            raise UserInputError(f"config: train.device={name}: this machine has {count} CUDA "
                                 f"device{'' if count == 1 else 's'} (use auto or cpu)")
        pin_numerics()
    return torch.device(name)


def describe_host(device: torch.device) -> str:
    """The machine that computes a run's floats, as one line: CPU model and whether it has
    AMX (precision.cpu_flags, where /proc/cpuinfo lists flags), torch build, torch's CPU
    kernel level and thread count, oneDNN's ISA cap, and the CUDA device where one is used.
    Records compare bit for bit only where the kernels are the same, so each run logs
    them."""
    cpu = platform.processor() or platform.machine()
    try:
        cpu = next((line.split(":", 1)[1].strip()
                    for line in Path("/proc/cpuinfo").read_text().splitlines()
                    if line.startswith("model name")), cpu)
    except OSError:  # not Linux
        pass
    if cpu_flags():  # where /proc/cpuinfo lists x86 flags
        cpu += " (AMX)" if "amx_tile" in cpu_flags() else " (no AMX)"
    line = (f"{cpu}; torch {torch.__version__}, CPU capability "
            f"{torch.backends.cpu.get_cpu_capability()}, {torch.get_num_threads()} thread(s)")
    if cap_came_too_late():
        line += ", the AVX2 cap set too late (torch ran before sdagger_cli was imported)"
    elif onednn_isa_cap():  # by default the cap of sdagger_cli._cap_cpu_kernels
        line += f", oneDNN ISA at most {onednn_isa_cap()}"
    if device.type == "cuda":
        line += f"; {torch.cuda.get_device_name(device)}"
    return line


@dataclass
class Normalisation:
    """Standardisation of the regression targets; the speed profile uses the speed's."""

    steering_mean: float
    steering_std: float
    speed_mean: float
    speed_std: float

    @staticmethod
    def fit(actions: np.ndarray) -> Normalisation:
        std = np.maximum(actions.std(axis=0), 1e-6)
        mean = actions.mean(axis=0)
        return Normalisation(float(mean[0]), float(std[0]), float(mean[1]), float(std[1]))

    def speeds(self, speeds, steering_column: bool = False) -> torch.Tensor:
        """The standardised speed row; with ``steering_column`` (model.wheel_angle_input) its
        last column is the executed steering command, standardised as the steering target."""
        x = (torch.as_tensor(speeds, dtype=torch.float32) - self.speed_mean) / self.speed_std
        if steering_column:
            steering = torch.as_tensor(speeds, dtype=torch.float32)[..., -1]
            x[..., -1] = (steering - self.steering_mean) / self.steering_std
        return x

    def undo(self, steering: torch.Tensor, speed: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Standardised network outputs -> steering (rad) and speed (m/s), as float64 arrays."""
        return (
            (steering * self.steering_std + self.steering_mean).double().cpu().numpy(),
            (speed * self.speed_std + self.speed_mean).double().cpu().numpy(),
        )

    def targets(self, actions: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        a = torch.as_tensor(actions, dtype=torch.float32)
        return (
            (a[:, 0] - self.steering_mean) / self.steering_std,
            (a[:, 1] - self.speed_mean) / self.speed_std,
        )


def image_batch(
    images: torch.Tensor,
    device: torch.device,
    brightness: float = 0.0,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """uint8 (B, H, W, 3) -> float (B, 3, H, W) in [0, 1], channels_last; augmented iff a
    generator is given (training)."""
    x = images.to(device, non_blocking=True).permute(0, 3, 1, 2).float().div_(255.0)
    if generator is not None and brightness > 0:
        u = torch.rand(len(x), generator=generator) * 2 - 1
        x = x.mul_((1 + brightness * u).to(device).view(-1, 1, 1, 1)).clamp_(0.0, 1.0)
    return x


@dataclass
class PolicyOutput:
    """A learner's answer for a batch of B observations."""

    steering: np.ndarray
    """(B,) steering, alpha units (rad)."""
    speed: np.ndarray
    """(B,) target speed, m/s."""
    class_probs: np.ndarray
    """(B, 7) class probabilities over labels.CLASS_NAMES."""
    doubt: np.ndarray | None = None
    """(B,) an ensemble's doubt (its members' mean scaled action variance); None for one
    policy."""

    @property
    def actions(self) -> np.ndarray:
        """(B, 2) of (steering, speed), the layout labels.scaled_l2 takes."""
        return np.stack([self.steering, self.speed], axis=1)

    def row(self, k: int) -> PolicyOutput:
        """Sample ``k`` alone, as a batch of one."""
        rows = slice(k, k + 1)
        doubt = None if self.doubt is None else self.doubt[rows]
        return PolicyOutput(self.steering[rows], self.speed[rows], self.class_probs[rows], doubt)


class Learner(Protocol):
    """What an algorithm trains and drives with: one :class:`Policy`, an
    :class:`EnsemblePolicy`, or either gated by a dedicated safety network
    (:class:`GatedPolicy`)."""

    device: torch.device
    members: list[Policy]
    """The networks saved for it (learning.checkpoint.save_learner): [itself] for a Policy."""

    def act(self, frames, speeds) -> PolicyOutput: ...

    def predict(self, samples: Samples, batch_size: int = 256) -> PolicyOutput: ...


class Policy:
    """pi_i: a trained network plus its normalisation; inference only, no augmentation.

    ``precision`` (fp32 or bf16) is that of its forward passes; by default the one its config
    (``train.precision``) names, so a loaded checkpoint acts as it was trained."""

    def __init__(
        self,
        model: MultiTaskNet,
        norm: Normalisation,
        model_config: ModelConfig,
        config: dict | None = None,
        device: torch.device | None = None,
        meta: dict | None = None,
        precision: str | None = None,
    ):
        self.device = device or torch.device("cpu")
        self.model = model.to(self.device).eval()
        self.norm = norm
        self.model_config = model_config
        self.config = config or {}
        self.meta = meta or {}
        named = precision or self.config.get("train", {}).get("precision", "fp32")
        self.precision = resolve_precision(named, self.device)
        self.fit_loss: float | None = None
        """The mean training loss of the last epoch of the fit that made it
        (learning.train.train_policy); None for a policy loaded from a checkpoint."""

    @property
    def members(self) -> list[Policy]:
        return [self]

    @torch.inference_mode()
    def act(self, frames, speeds) -> PolicyOutput:
        """frames: uint8 ROI (B, 59, 255, 3) or one (59, 255, 3); speeds: (B, H) or (H,)."""
        frames = np.asarray(frames)
        speeds = np.asarray(speeds, np.float32)
        if frames.ndim == 3:
            frames, speeds = frames[None], speeds[None]
        images = image_batch(torch.from_numpy(np.ascontiguousarray(frames)), self.device)
        with autocast(self.precision, self.device):
            outputs = self.model(images, self.norm.speeds(
                speeds, self.model_config.wheel_angle_input).to(self.device))
        # Outputs and the class softmax in fp32: bf16 would round the probabilities that the
        # rules' thresholds (P(unsafe) > 0.5) compare, and the actions the l2 metric scores.
        steering, speed, logits = (t.float() for t in outputs)
        steering, speed = self.norm.undo(steering, speed)
        return PolicyOutput(steering, speed, torch.softmax(logits, dim=1).double().cpu().numpy())

    def predict(self, samples: Samples, batch_size: int = 256) -> PolicyOutput:
        """Batched act over a stored set of samples."""
        outs = [
            self.act(samples.images[i : i + batch_size], samples.speeds[i : i + batch_size])
            for i in range(0, len(samples), batch_size)
        ]
        return PolicyOutput(*(np.concatenate([getattr(o, k) for o in outs])
                              for k in ("steering", "speed", "class_probs")))


class GatedPolicy:
    """A driver and its dedicated safety network (``algo.detector_network=dedicated``,
    algorithms.detector): the driver's actions (and doubt), the safety network's class
    probabilities. It is saved as the driver's members plus ``detector.pt``
    (learning.checkpoint)."""

    def __init__(self, driver: Learner, detector: Policy):
        self.driver, self.detector = driver, detector
        self.device = driver.device

    @property
    def members(self) -> list[Policy]:
        return self.driver.members

    def _gate(self, driven: PolicyOutput, detected: PolicyOutput) -> PolicyOutput:
        return PolicyOutput(driven.steering, driven.speed, detected.class_probs, driven.doubt)

    def act(self, frames, speeds) -> PolicyOutput:
        return self._gate(self.driver.act(frames, speeds), self.detector.act(frames, speeds))

    def predict(self, samples: Samples, batch_size: int = 256) -> PolicyOutput:
        return self._gate(self.driver.predict(samples, batch_size),
                          self.detector.predict(samples, batch_size))


def fit_loss(learner: Learner) -> float | None:
    """The last epoch's mean training loss of the fit that made ``learner``, its members'
    mean for an ensemble; None when any member was not fitted here (loaded)."""
    losses = [member.fit_loss for member in learner.members]
    return None if any(loss is None for loss in losses) else float(np.mean(losses))


def driver_of(learner: Learner) -> Learner:
    """What drives: ``learner`` itself, or a :class:`GatedPolicy`'s driver (what the next fit
    warm-starts from)."""
    return learner.driver if isinstance(learner, GatedPolicy) else learner


class EnsemblePolicy:
    """K policies acting as one: mean action, mean class probabilities, and doubt."""

    def __init__(self, members: list[Policy], labels: LabelsConfig):
        self.members = members
        self.labels = labels
        self.device = members[0].device

    def _combine(self, outputs: list[PolicyOutput]) -> PolicyOutput:
        actions = np.stack([o.actions for o in outputs])
        spread = actions.std(axis=0)
        spread[:, 0] = np.degrees(spread[:, 0])
        doubt = np.mean((spread * action_scale(self.labels)) ** 2, axis=1)
        mean = actions.mean(axis=0)
        probs = np.mean([o.class_probs for o in outputs], axis=0)
        return PolicyOutput(mean[:, 0], mean[:, 1], probs, doubt)

    def act(self, frames, speeds) -> PolicyOutput:
        return self._combine([m.act(frames, speeds) for m in self.members])

    def predict(self, samples, batch_size: int = 256) -> PolicyOutput:
        return self._combine([m.predict(samples, batch_size) for m in self.members])
