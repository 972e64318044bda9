"""Checkpoints: a policy as a plain dict (state_dict of tensors plus metadata: resolved config,
model config, normalisation, versions) written with torch.save and read with
``weights_only=True`` (no pickled code runs); a learner as a folder of ``policy_<k>.pt``, one
per member.
"""

from __future__ import annotations

import platform
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from sdagger_cli import __version__
from sdagger_cli.config.schema import Config, ModelConfig
from sdagger_cli.errors import UserInputError
from sdagger_cli.io import atomic_write
from sdagger_cli.learning.model import MultiTaskNet
from sdagger_cli.learning.policy import (
    EnsemblePolicy,
    Learner,
    Normalisation,
    Policy,
    resolve_device,
)

CHECKPOINT_FORMAT = "sdagger-policy-v1"


def save_checkpoint(policy: Policy, path: Path, meta: dict | None = None) -> None:
    """state_dict + metadata as a plain dict, written atomically."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "state_dict": {k: v.detach().cpu() for k, v in policy.model.state_dict().items()},
        "model_config": asdict(policy.model_config),
        "normalisation": asdict(policy.norm),
        "config": policy.config,
        "roi_shape": list(policy.model.roi_shape),
        "versions": {
            "sdagger": __version__,
            "torch": str(torch.__version__),
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
        "meta": meta or {},
    }
    atomic_write(Path(path), lambda tmp: torch.save(payload, tmp))


def load_checkpoint(path: Path, device: str = "auto") -> Policy:
    """The Policy saved by :func:`save_checkpoint` (``weights_only=True``: no pickled code)."""
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise UserInputError(f"checkpoint {path} cannot be read: {error}") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise UserInputError(f"checkpoint {path} is not an sdagger policy ({CHECKPOINT_FORMAT})")
    model_config = ModelConfig(**payload["model_config"])
    model = MultiTaskNet(model_config, tuple(payload["roi_shape"]))
    model.load_state_dict(payload["state_dict"])
    model = model.to(memory_format=torch.channels_last)
    norm = Normalisation(**payload["normalisation"])
    return Policy(
        model, norm, model_config, payload["config"], resolve_device(device), payload["meta"]
    )


def save_learner(learner: Learner, directory: Path, meta: dict) -> None:
    members = learner.members
    for k, member in enumerate(members):
        save_checkpoint(member, directory / f"policy_{k}.pt", meta)


def load_learner(path: Path, config: Config):
    """A checkpoint file, or a folder of policy_*.pt (a run's iter_<i>/ or best/): one policy,
    or an ensemble when the folder holds several."""
    if Path(path).is_file():
        return load_checkpoint(path, config.train.device)
    directory = path
    paths = sorted(Path(directory).glob("policy_*.pt"))
    members = [load_checkpoint(p, config.train.device) for p in paths]
    if not members:
        raise UserInputError(f"{directory}: no policy checkpoints")
    return members[0] if len(members) == 1 else EnsemblePolicy(members, config.labels)
