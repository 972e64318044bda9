"""ThriftyDAgger (Hoque et al. 2021, "ThriftyDAgger: Budget-Aware Novelty and Risk Gating for
Interactive Imitation Learning"): an ensemble drives; the expert takes over when the state is
novel or risky, and hands back when the learner agrees with it again and the state is safe.

- Novelty: the ensemble's action variance (EnsembleDAgger's doubt, the same members and
  training: this class *is* an EnsembleDagger with another gate). Take over when it exceeds
  delta_h.
- Risk: Q_risk(s, a), the probability that the car stays on the road for the next
  ``algo.risk_horizon`` steps under the learner (their "task success", here staying on the
  road). Take over when Q_risk(s, pi(s)) < beta_h.
- Hand back when ||pi(s) - pi*(s)|| is below the learner's mean discrepancy on held-out expert
  data and Q_risk(s, pi(s)) is above its median (their switch-back rule).
- Thresholds from the target intervention rate ``algo.target_rate`` (alpha_h, 0.01 as in the
  reference's ``--targetrate``): delta_h is the (1 - alpha_h) quantile of the novelty, and
  beta_h the alpha_h quantile of Q_risk, over the states the learner drives to alone.
- Every state the expert drives is labelled (a query), the hand-back state too.

Where ours differs from the reference (ryanhoque/thriftydagger, ``thrifty/algos/thriftydagger.py``):
- Q_risk is learned before every iteration from that drive, the learner alone for
  ``loop.calibration_steps`` car-steps (the reference's ``test_agent`` rollouts play this part),
  as a classifier of the observed outcome (a Monte Carlo target over H steps) rather than by
  Bellman backups with gamma = 0.9999; it is one network (the policy's architecture with the
  action as an extra input) instead of the min of two, and its batches hold at least
  ``algo.risk_rare_share`` (0.1, the reference's ``pos_fraction``) of the rarer outcome.
- When that drive never leaves the road, Q_risk has no failure to learn from: the risk rule is
  off for the iteration (the row's ``risk_failures`` is 0) and novelty gates alone.
- Thresholds are set once per iteration from that drive, not after every episode; the
  hand-back discrepancy is the validation report's mean l2 (the reference: the mean squared
  discrepancy over its training buffer).
- Policies are trained as every algorithm's here (``loop.warm_start``), not from scratch.
Under ``loop.protocol=calibrated`` the target rate is ``loop.query_rate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import (
    Decision,
    StepView,
    calibrated_threshold,
)
from sdagger_cli.algorithms.ensembledagger import EnsembleDagger
from sdagger_cli.config.schema import Config, ModelConfig, check_ranges, ranged
from sdagger_cli.labels import scaled_l2
from sdagger_cli.learning.model import MultiTaskNet, init_weights, mlp
from sdagger_cli.learning.policy import Normalisation, image_batch, resolve_device

UNKNOWN = -1
"""An outcome the drive ended before seeing (fewer than H steps after the state, none off)."""


@dataclass
class ThriftyParams:
    members: int = ranged(5, 2, 64)
    """The ensemble's size (the reference's ``num_nets``), in [2, 64]."""
    target_rate: float = ranged(0.01, 0.0, 0.5, lo_open=True, hi_open=True)
    """alpha_h, in (0, 0.5): the share of the learner's own states each rule would hand over."""
    risk_horizon: int = ranged(30, 1, 10000)
    """H, in [1, 10000]: Q_risk predicts staying on the road for this many steps (3 s at
    10 Hz)."""
    risk_epochs: int = ranged(5, 1, 10000)
    """Epochs of Q_risk's training per iteration (the reference's ``bc_epochs``), in
    [1, 10000]."""
    risk_rare_share: float = ranged(0.1, 0.0, 1.0, hi_open=True)
    """The rarer outcome's least share of each Q_risk batch (the reference's pos_fraction),
    in [0, 1)."""

    def validate(self) -> None:
        check_ranges("algo", self)


def horizon_outcomes(car: np.ndarray, left_road: np.ndarray, horizon: int) -> np.ndarray:
    """Per step of a drive (steps in the order driven; ``car`` which car, ``left_road`` whether
    the step left the road, after which that car restarts): 0 if the car leaves the road
    within ``horizon`` steps from it (that step included), 1 if it drives ``horizon`` steps
    and stays on, :data:`UNKNOWN` if the drive ended first."""
    car, left_road = np.asarray(car), np.asarray(left_road, bool)
    outcomes = np.full(len(car), UNKNOWN, np.int64)
    for k in np.unique(car):
        steps = np.flatnonzero(car == k)
        start = 0
        ends = [i for i, step in enumerate(steps) if left_road[step]] + [None]
        for end in ends:
            stop = len(steps) if end is None else end + 1
            for position in range(start, stop):
                ahead = stop - position  # steps from this one to the segment's last, included
                if end is not None and ahead <= horizon:
                    outcomes[steps[position]] = 0
                elif ahead >= horizon:
                    outcomes[steps[position]] = 1
            start = stop
    return outcomes


class RiskNet(nn.Module):
    """Q_risk(s, a): the policy network's trunk (learning.model.MultiTaskNet.features) with the
    standardised action appended, then one hidden layer to a logit."""

    def __init__(self, cfg: ModelConfig, roi_shape: tuple[int, int]):
        super().__init__()
        self.trunk = MultiTaskNet(cfg, roi_shape)
        joint = cfg.visual_fc[-1] + cfg.speed_fc[-1] + 2
        self.head = nn.Sequential(*mlp([joint, cfg.head_fc]), nn.Linear(cfg.head_fc, 1))

    def forward(self, images, speeds, actions) -> torch.Tensor:
        joint = torch.cat([self.trunk.features(images, speeds), actions], dim=1)
        return self.head(joint).squeeze(1)


class RiskCritic:
    """A trained :class:`RiskNet` and its normalisation; call it for P(stays on the road)."""

    def __init__(self, net: RiskNet, norm: Normalisation, device: torch.device):
        self.net, self.norm, self.device = net.eval(), norm, device

    def _inputs(self, frames, speeds, actions, rows):
        images = image_batch(torch.from_numpy(np.ascontiguousarray(frames[rows])), self.device)
        steering, speed = self.norm.targets(np.asarray(actions[rows], np.float32))
        return (images, self.norm.speeds(speeds[rows]).to(self.device),
                torch.stack([steering, speed], dim=1).to(self.device))

    @torch.inference_mode()
    def __call__(self, frames: np.ndarray, speeds: np.ndarray,
                 actions: np.ndarray) -> np.ndarray:
        out = [torch.sigmoid(self.net(*self._inputs(frames, speeds, actions,
                                                     slice(i, i + 256))))
               for i in range(0, len(frames), 256)]
        return torch.cat(out).double().cpu().numpy()

    @classmethod
    def fit(cls, frames, speeds, actions, outcomes, config: Config, generator: torch.Generator,
            epochs: int, rare_share: float) -> RiskCritic:
        """Binary cross-entropy on ``outcomes`` (1 stays on the road), Adam at 1e-3 (the
        reference's), from an initialisation drawn from ``generator``."""
        device = resolve_device(config.train.device)
        net = init_weights(RiskNet(config.model, frames.shape[1:3]), generator)
        net = net.to(memory_format=torch.channels_last).to(device).train()
        critic = cls(net, Normalisation.fit(np.asarray(actions, np.float64)), device)
        targets = torch.as_tensor(outcomes, dtype=torch.float32)
        weights = _sampling_weights(np.asarray(outcomes), rare_share)
        optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
        batch = config.train.batch_size
        net.train()
        for _ in range(epochs):
            order = torch.multinomial(weights, len(outcomes), replacement=True,
                                      generator=generator).numpy()
            for start in range(0, len(order), batch):
                rows = order[start : start + batch]
                logits = net(*critic._inputs(frames, speeds, actions, rows))
                loss = F.binary_cross_entropy_with_logits(logits, targets[rows].to(device))
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
        net.eval()
        return critic


def _sampling_weights(outcomes: np.ndarray, rare_share: float) -> torch.Tensor:
    """Per-sample draw weights: uniform, except that the rarer outcome, when its share is below
    ``rare_share``, is drawn with that share."""
    rare = int(np.mean(outcomes) < 0.5)
    is_rare = outcomes == rare
    weights = np.ones(len(outcomes))
    share = is_rare.mean()
    if 0 < share < rare_share:
        weights[is_rare] = rare_share / share
        weights[~is_rare] = (1 - rare_share) / (1 - share)
    return torch.as_tensor(weights, dtype=torch.float64)


@register("thriftydagger", title="ThriftyDAgger", rank=80, cite="Hoque et al. 2021")
class ThriftyDagger(EnsembleDagger):
    Params = ThriftyParams

    def relative_cost(self) -> float:
        return float(self.params.members) + 1.0

    @property
    def target_rate(self) -> float:
        return self.config.loop.query_rate if self.calibrating else self.params.target_rate

    def begin_iteration(self, iteration, validation, own_drive=None, generator=None):
        drive = own_drive(keep_observations=True)
        rate = self.target_rate
        self._novelty = calibrated_threshold(drive.doubt, rate)
        self._handback_l2 = float(validation["mean_l2"])
        outcomes = horizon_outcomes(drive.car, drive.left_road, self.params.risk_horizon)
        known = outcomes != UNKNOWN
        failures = int(np.sum(outcomes == 0))
        self._critic, self._risky, self._safe = None, None, None
        if failures and np.any(outcomes == 1):
            self._critic = RiskCritic.fit(
                drive.frames[known], drive.speeds[known], drive.actions[known], outcomes[known],
                self.config, generator, self.params.risk_epochs, self.params.risk_rare_share)
            q = self._critic(drive.frames, drive.speeds, drive.actions)
            self._risky = float(np.quantile(q, rate))
            self._safe = float(np.median(q))
        return {"threshold": round(self._novelty, 6),
                "handback_threshold": round(self._handback_l2, 6),
                "risk_threshold": None if self._risky is None else round(self._risky, 6),
                "risk_failures": failures}

    def round_risk(self, frames, speeds, output):
        if self._critic is None:
            return None
        return self._critic(frames, speeds, output.actions)

    def decide(self, step: StepView) -> Decision:
        risk_on = step.risk is not None  # a Q_risk this iteration (round_risk)
        if not step.expert_in_control:
            novel = step.doubt is not None and step.doubt > self._novelty
            risky = risk_on and step.risk < self._risky
            if not (novel or risky):
                return Decision(expert_drives=False, query=False)
        error = float(scaled_l2(step.action, step.expert_action(), self.config.labels))
        back = error < self._handback_l2 and (not risk_on or step.risk > self._safe)
        return Decision(expert_drives=True, query=True, hand_back=back)
