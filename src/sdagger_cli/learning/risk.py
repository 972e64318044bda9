"""ThriftyDAgger's Q_risk, a learner (its rule is algorithms.thriftydagger's): the data it
learns from (a buffer of drives, the oldest dropped first), its targets (Bellman backups or
H-step outcomes) and the twin critics over member 0's frozen trunk features, trained as the
reference trains them."""

from __future__ import annotations

import copy
from typing import Protocol

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from sdagger_cli.data.drives import SoloDrive
from sdagger_cli.learning.policy import EnsemblePolicy, Policy, image_batch


class RiskSettings(Protocol):
    """What Q_risk's fit reads of its algorithm's parameters (ThriftyDAgger's ``Params``:
    algorithms.thriftydagger.ThriftyParams documents each)."""

    gamma: float
    risk_target: str
    risk_horizon: int
    risk_hidden: int
    risk_updates: int
    risk_batch: int
    risk_positive_share: float

UNKNOWN = -1
"""An outcome the drive ended before seeing (fewer than H steps after the state, none off)."""


def episode_transitions(car, left_road, episode_steps: int):
    """Transitions of a drive (steps in the order driven; ``car`` which car, ``left_road``
    whether the step left the road, after which that car restarts): per step (reward, done,
    next step's index, valid). A failure (left the road) is reward 0, done; a car's
    ``episode_steps``-th step of an episode on the road is reward 1, done (success); any other
    step links to the same car's next step (reward 0), or, when the car drives no more, is a
    time boundary (not valid)."""
    car, left_road = np.asarray(car), np.asarray(left_road, bool)
    n = len(car)
    reward, done = np.zeros(n, np.float32), np.zeros(n, np.float32)
    nxt, valid = np.arange(n), np.ones(n, bool)
    for k in np.unique(car):
        steps = np.flatnonzero(car == k)
        count = 0
        for position, step in enumerate(steps):
            count += 1
            if left_road[step] or count >= episode_steps:
                done[step], reward[step] = 1.0, float(not left_road[step])
                count = 0
            elif position + 1 < len(steps):
                nxt[step] = steps[position + 1]
            else:
                valid[step] = False
    return reward, done, nxt, valid


def bellman_targets(reward, done, q_next, gamma: float) -> np.ndarray:
    """y = r + gamma (1 - d) Q'(s', a'), the reference's backup (Q' the min of the twin
    targets at the ensemble's action)."""
    return (np.asarray(reward, np.float64)
            + gamma * (1.0 - np.asarray(done, np.float64)) * np.asarray(q_next, np.float64))


def horizon_outcomes(car: np.ndarray, left_road: np.ndarray, horizon: int) -> np.ndarray:
    """Per step of a drive (as :func:`episode_transitions`): 0 if the car leaves the road within
    ``horizon`` steps from it (that step included), 1 if it drives ``horizon`` steps and stays
    on, :data:`UNKNOWN` if the drive ended first (``risk_target=horizon``)."""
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




DRIVE_FIELDS = ("frames", "speeds", "actions", "car", "left_road")
"""What Q_risk keeps of a drive (rollout.SoloDrive's fields, one row per step in the order driven:
observation, executed action, which car, whether the step left the road)."""


def drive_of(frames, speeds, actions, car, left_road) -> SoloDrive:
    return SoloDrive(None, None, actions=np.asarray(actions), frames=np.asarray(frames),
                    speeds=np.asarray(speeds), car=np.asarray(car),
                    left_road=np.asarray(left_road, bool))


def drive_tail(drive: SoloDrive, count: int) -> SoloDrive:
    """The last ``count`` steps of ``drive`` (a car's earlier steps dropped)."""
    cut = slice(max(len(drive.car) - count, 0), None)
    return drive_of(*(getattr(drive, name)[cut] for name in DRIVE_FIELDS))


class RiskBuffer:
    """Q_risk's data: the drives it learns from, oldest first, at most ``limit`` steps in all
    (``algo.risk_buffer``)."""

    def __init__(self, limit: int):
        self.limit = limit
        self.drives: list[SoloDrive] = []

    def add(self, drive: SoloDrive) -> None:
        """Add ``drive``, dropping the oldest steps beyond the limit."""
        self.drives.append(drive)
        total = sum(len(d.car) for d in self.drives)
        while total > self.limit:
            excess, oldest = total - self.limit, len(self.drives[0].car)
            if oldest <= excess:
                self.drives.pop(0)
                total -= oldest
            else:
                self.drives[0] = drive_tail(self.drives[0], oldest - excess)
                total = self.limit


class RiskCritic:
    """Q_risk(s, a) = min(Q1, Q2) over member 0's frozen trunk features and the standardised
    action (module docstring); call it for the values of a batch."""

    def __init__(self, policy: Policy, net: TwinQ | None):
        self.policy, self.net = policy, net

    @torch.inference_mode()
    def features(self, frames: np.ndarray, speeds: np.ndarray) -> torch.Tensor:
        policy, out = self.policy, []
        for i in range(0, len(frames), 256):
            images = image_batch(torch.from_numpy(np.ascontiguousarray(frames[i:i + 256])),
                                 policy.device)
            out.append(policy.model.features(
                images, policy.norm.speeds(np.asarray(speeds[i:i + 256], np.float32),
                                           policy.model_config.wheel_angle_input)
                .to(policy.device)).float())
        return torch.cat(out)

    def inputs(self, features: torch.Tensor, actions: np.ndarray) -> torch.Tensor:
        steering, speed = self.policy.norm.targets(np.asarray(actions, np.float32))
        action = torch.stack([steering, speed], dim=1).to(features.device).float()
        return torch.cat([features, action], dim=1)

    @torch.inference_mode()
    def values(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x).min(dim=0).values

    def __call__(self, frames, speeds, actions) -> np.ndarray:
        values = self.values(self.inputs(self.features(frames, speeds), actions))
        return values.double().cpu().numpy()


class TwinQ(nn.Module):
    """``count`` Q networks (the reference's q1, q2) as one batched MLP: (in, hidden, hidden, 1)
    with ReLU and a sigmoid output (its MLPQFunction); forward gives (count, B). Batched so one
    update costs a handful of kernel calls instead of a few dozen. Its weights are drawn on the
    CPU from ``generator`` and then placed on ``device``: every device starts from the same
    weights, drawn from the same stream."""

    def __init__(self, width: int, hidden: int, generator: torch.Generator, count: int = 2,
                 device: torch.device | str = "cpu"):
        super().__init__()
        sizes = [width, hidden, hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            layer = torch.empty(count, n_in, n_out)
            for k in range(count):  # Kaiming-uniform, as learning.model.init_weights
                nn.init.kaiming_uniform_(layer[k].T, nonlinearity="relu", generator=generator)
            self.weights.append(nn.Parameter(layer.to(device)))
            self.biases.append(nn.Parameter(torch.zeros(count, 1, n_out, device=device)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = x.unsqueeze(0).expand(len(self.weights[0]), *x.shape)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = torch.baddbmm(b, h, w)
            h = torch.sigmoid(h) if i == last else torch.relu(h)
        return h.squeeze(2)


def _batch(positive: np.ndarray, negative: np.ndarray, size: int, share: float,
           generator: torch.Generator) -> np.ndarray:
    """The reference's pos_fraction batch: min(#positive, int(size x share)) positives, the rest
    negatives, each drawn without replacement (with, when too few)."""
    def draw(pool: np.ndarray, count: int) -> np.ndarray:
        if count == 0 or not len(pool):
            return pool[:0]
        if count <= len(pool):
            return pool[torch.randperm(len(pool), generator=generator)[:count].numpy()]
        return pool[torch.randint(0, len(pool), (count,), generator=generator).numpy()]

    pos = min(len(positive), int(size * share))
    if not len(negative):
        pos = size
    return np.concatenate([draw(positive, pos), draw(negative, size - pos)])


def fit_risk_critic(learner: EnsemblePolicy, drives: list[SoloDrive], params: RiskSettings,
                    episode_steps: int, generator: torch.Generator) -> tuple[RiskCritic, int]:
    """Q_risk trained on ``drives`` (module docstring), and the failures among its data."""
    policy = learner.members[0]
    frames = np.concatenate([d.frames for d in drives])
    speeds = np.concatenate([d.speeds for d in drives])
    actions = np.concatenate([d.actions for d in drives])
    reward, done, nxt, valid, failures, offset = [], [], [], [], 0, 0
    for d in drives:
        if params.risk_target == "bellman":
            r, e, n, v = episode_transitions(d.car, d.left_road, episode_steps)
        else:
            outcome = horizon_outcomes(d.car, d.left_road, params.risk_horizon)
            r, e = outcome.astype(np.float32), np.ones(len(d.car), np.float32)
            n, v = np.arange(len(d.car)), outcome != UNKNOWN
        reward.append(r)
        done.append(e)
        nxt.append(n + offset)
        valid.append(v)
        failures += int(np.sum(d.left_road))
        offset += len(d.car)
    reward, done = np.concatenate(reward), np.concatenate(done)
    nxt, rows = np.concatenate(nxt), np.flatnonzero(np.concatenate(valid))
    critic = RiskCritic(policy, None)
    x = critic.inputs(critic.features(frames, speeds), actions)
    bellman = params.risk_target == "bellman"
    net = TwinQ(x.shape[1], params.risk_hidden, generator, 2 if bellman else 1,
                device=x.device)
    critic.net = net.eval()
    if not len(rows):
        return critic, failures
    x_next = None
    if bellman:
        next_actions = np.concatenate([  # a' = the ensemble's mean action
            learner.act(frames[i:i + 256], speeds[i:i + 256]).actions
            for i in range(0, len(frames), 256)])
        x_next = critic.inputs(x.narrow(1, 0, x.shape[1] - 2), next_actions).index_select(
            0, torch.from_numpy(nxt).to(x.device))
        positive = rows[reward[rows] == 1]  # rewarded transitions: the reference's pos_fraction
    else:
        positive = rows[reward[rows] == 0]  # the rarer failures
    train_twin_q(net, x, x_next, reward, done, positive, np.setdiff1d(rows, positive), params,
                 generator)
    return critic, failures


def train_twin_q(net: TwinQ, x: torch.Tensor, x_next: torch.Tensor | None, reward: np.ndarray,
                 done: np.ndarray, positive: np.ndarray, negative: np.ndarray,
                 params: RiskSettings, generator: torch.Generator) -> None:
    """``params.risk_updates`` Adam steps of ``net`` on the rows ``x`` (on ``net``'s device):
    Bellman backups through a Polyak-averaged copy where ``x_next`` (the next rows) is given,
    else binary cross-entropy against ``reward`` (the H-step outcomes). Batches are drawn on
    the CPU from ``generator`` and moved to ``x.device``, so every device sees the same rows
    (gathered with index_select, the same copy as indexing: tensor methods, which the CPU-only
    suite can also trace on fake CUDA tensors)."""
    bellman = x_next is not None
    target = copy.deepcopy(net) if bellman else None
    reward_t = torch.from_numpy(reward).to(x.device)
    done_t = torch.from_numpy(done).to(x.device)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    net.train()
    params_now, params_target = list(net.parameters()), (
        list(target.parameters()) if bellman else [])
    for update in range(params.risk_updates):
        idx = torch.from_numpy(_batch(positive, negative, params.risk_batch,
                                      params.risk_positive_share, generator)).to(x.device)
        q = net(x.index_select(0, idx))
        if bellman:
            with torch.no_grad():
                y = (reward_t.index_select(0, idx)
                     + params.gamma * (1 - done_t.index_select(0, idx))
                     * target(x_next.index_select(0, idx)).min(dim=0).values)
            loss = F.mse_loss(q, y.expand_as(q), reduction="sum") / len(idx)  # q1's + q2's
        else:
            loss = F.binary_cross_entropy(q.select(0, 0), reward_t.index_select(0, idx))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if bellman and update % 2 == 0:  # Polyak, as the reference's every second update
            with torch.no_grad():
                torch._foreach_mul_(params_target, 0.995)
                torch._foreach_add_(params_target, params_now, alpha=0.005)
    net.eval()
