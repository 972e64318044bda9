"""ThriftyDAgger (Hoque et al. 2021, "ThriftyDAgger: Budget-Aware Novelty and Risk Gating for
Interactive Imitation Learning", their Algorithm 1): a bagged ensemble drives; the expert takes
over when the state is novel or risky, and hands back when the learner agrees with it again and
the state is safe. Every state the expert drives is labelled (a query), the hand-back state too.

Rules, as the reference code (ryanhoque/thriftydagger, ``thrifty/algos/thriftydagger.py``) has
them, with doubt = the members' action variance (EnsembleDAgger's, scaled units) and Q_risk(s, a)
= the discounted probability that the episode ends on the road:
- novelty: take over when doubt(s) > delta_h (rule "novelty");
- risk: else take over when Q_risk(s, pi(s)) < beta_h (rule "risk");
- hand back when ||pi(s) - pi*(s)||^2 < beta_r and Q_risk(s, pi(s)) > eps_r.
The iteration row counts each: ``takeovers_novelty``, ``takeovers_risk``, ``handbacks``.

Episodes. Our rollouts are continuous drives of ``loop.rollout_cars`` cars; an *episode* is one
car's drive from its start (or restart) until it leaves the road (a failure) or has driven
``algo.episode_steps`` steps (100 = 10 s at 10 Hz; the reference's 175 steps are 8.75 s at its
20 Hz), a success; the car drives on and its next step starts its next episode. A car still
mid-episode when a drive stops is a time boundary (its last step is no transition).

Thresholds and their schedule (the reference's):
- delta_h is the (1 - alpha_h) quantile (``sorted(x)[int((1 - alpha_h) n)]``) of the doubt, and
  beta_h the alpha_h quantile and eps_r the median of Q_risk(s, pi(s)), over the robot-driven
  states of this iteration's interactive rollout so far; re-estimated after every episode of
  any car once more than 25 such states are in (:func:`episode_thresholds`). alpha_h is
  ``algo.target_rate`` (0.01, their ``--targetrate``); ``loop.protocol=calibrated`` uses
  ``loop.query_rate``.
- beta_r is the ensemble's mean squared discrepancy (scaled l2 squared) over its training
  buffer (:func:`mean_squared_discrepancy`).

Q_risk (the reference's ``q_learning=True``, gamma 0.9999): twin critics trained by Bellman
backups y = r + gamma (1 - d) min(Q1', Q2')(s', mean ensemble action at s') (target networks,
Polyak 0.995 every second update), r = 1 on a successful episode end, d = 1 at any end; Adam
at 1e-3, 12 500 updates of 50 transitions per iteration (their bc_epochs x grad_steps x 5, batch
100 // 2), at least ``algo.risk_positive_share`` (their pos_fraction 0.1) of each batch
rewarded; re-initialised every iteration and trained, before the iteration's rollout, on all
the data it has (``algo.risk_buffer`` = 30 000 transitions, their replay_size): every
transition of the earlier interactive rollouts, robot's and expert's, failures included, and
the learner's solo drives (``loop.calibration_steps``, as their ``test_agent`` rollouts).
Members are bagged: each retraining fits member k on its own bootstrap resample of D_i
(:func:`bootstrap_indices`, drawn from the member's seed), as their ``num_nets`` loop.

Ours, and every departure as a named variant (``algo.NAME=VALUE``):
- ``risk_target=horizon`` (variant): Q_risk as a classifier of the Monte Carlo outcome "stays
  on the road for the next ``algo.risk_horizon`` steps" (:func:`horizon_outcomes`) instead of
  Bellman backups; a shorter, fixed-horizon risk that needs no bootstrapping through the
  0.9999-discounted chain, whose failure signal travels back only as fast as the target
  networks follow.
- ``bootstrap=false`` (variant): every member fits all of D_i (our earlier unbagged ensemble).
- Q_risk reads the learner's frozen trunk features (member 0's [visual, speed] features, as
  the class head does) and the standardised action through an MLP (256, 256) with a sigmoid,
  the reference's MLPQFunction, instead of a network on the raw observation: a CNN critic
  trained by 12 500 updates per iteration would take about two hours of CPU per iteration.
- D0 does not enter Q_risk (the reference adds its demonstrations with a success at each
  end): D0 keeps one state in ``data.record_every`` and no next states.
- The thresholds of an iteration start from the learner's solo drive (the same quantiles),
  where the reference carries the last ones over from the previous iteration (its first
  delta_h from held-out D0, beta_h = 0.48 and eps_r = 0.495 a priori): our learner changed
  since, and a resumed run needs nothing from the interrupted one.
- beta_r is recomputed after every retraining over D_i, where the reference computes it once,
  from pi_0 on D0: the same statistic for the learner that drives.
- The initial ensemble is EnsembleDAgger's (pi_0 and K - 1 members of the shared start, not
  bagged) so that the two start alike; bagging begins with the first retraining.
- Policies warm-start (``loop.warm_start``, the project's shared choice), where the reference
  retrains from scratch.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import Decision, Plan, StepView
from sdagger_cli.algorithms.ensembledagger import EnsembleDagger, member_generators
from sdagger_cli.algorithms.rollout import OwnDrive
from sdagger_cli.config.schema import check_ranges, ranged
from sdagger_cli.data.samples import Samples
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import scaled_l2
from sdagger_cli.learning.policy import EnsemblePolicy, Policy, image_batch
from sdagger_cli.learning.train import train_policy

UNKNOWN = -1
"""An outcome the drive ended before seeing (fewer than H steps after the state, none off)."""
MIN_ESTIMATES = 25
"""The reference re-estimates its thresholds once more than this many states are in."""
RISK_TARGETS = ("bellman", "horizon")


@dataclass
class ThriftyParams:
    members: int = ranged(5, 2, 64)
    """The ensemble's size (the reference's ``num_nets``), in [2, 64]."""
    target_rate: float = ranged(0.01, 0.0, 0.5, lo_open=True, hi_open=True)
    """alpha_h, in (0, 0.5): the share of robot-driven states each take-over rule would flag
    (--targetrate)."""
    episode_steps: int = ranged(100, 1, 1_000_000)
    """An episode's steps per car (10 s), in [1, 1e6]; it ends earlier when the car leaves the
    road."""
    bootstrap: bool = True
    """Bag the members: each retraining fits member k on a bootstrap resample of D_i."""
    risk_target: str = "bellman"
    """bellman: the reference's Q-learning; horizon: a classifier of the H-step outcome."""
    gamma: float = ranged(0.9999, 0.0, 1.0, lo_open=True)
    """The discount of the Bellman backups (the reference's), in (0, 1]."""
    risk_updates: int = ranged(12500, 1, 10_000_000)
    """Q_risk's gradient updates per iteration (the reference's bc_epochs x grad_steps x 5), in
    [1, 1e7]."""
    risk_batch: int = ranged(50, 1, 65536)
    """Transitions per update (the reference's batch_size // 2), in [1, 65536]."""
    risk_positive_share: float = ranged(0.1, 0.0, 1.0, hi_open=True)
    """Least share of each batch with reward 1 (bellman) or a failure outcome (horizon): the
    reference's pos_fraction; in [0, 1)."""
    risk_buffer: int = ranged(30000, 1, 1_000_000)
    """The most transitions Q_risk keeps, oldest dropped first (the reference's replay_size;
    about 45 KB each: the image); in [1, 1e6]."""
    risk_hidden: int = ranged(256, 1, 65536)
    """Width of Q_risk's two hidden layers (the reference's hidden_sizes), in [1, 65536]."""
    risk_horizon: int = ranged(30, 1, 10000)
    """risk_target=horizon only: H, Q_risk predicts staying on the road for H steps (3 s); in
    [1, 10000]."""

    def validate(self) -> None:
        check_ranges("algo", self)
        if self.risk_target not in RISK_TARGETS:
            raise UserInputError(f"config: algo.risk_target must be one of "
                                 f"{', '.join(RISK_TARGETS)}, got {self.risk_target!r}")


# ------------------------------------------------------------------------- pure rules


def bootstrap_indices(n: int, generator: torch.Generator) -> np.ndarray:
    """n draws with replacement from range(n) (a bootstrap resample), sorted so the resample
    keeps D_i's order; the same for the same generator state."""
    return np.sort(torch.randint(0, n, (n,), generator=generator).numpy())


def episode_thresholds(doubts, risks, rate: float, minimum: int = MIN_ESTIMATES):
    """(delta_h, beta_h, eps_r) from the robot-driven states' doubts and Q_risk values, as the
    reference re-estimates them after an episode: ``sorted(doubts)[int((1 - rate) n)]``,
    ``sorted(risks, reverse=True)[int((1 - rate) n)]`` and ``sorted(risks)[int(n / 2)]``;
    beta_h and eps_r None without risks. None while there are ``minimum`` states or fewer."""
    n = len(doubts)
    if n <= minimum:
        return None
    index = int((1 - rate) * n)
    novelty = float(np.sort(np.asarray(doubts, np.float64))[index])
    if risks is None or len(risks) != n:
        return novelty, None, None
    ordered = np.sort(np.asarray(risks, np.float64))
    return novelty, float(ordered[::-1][index]), float(ordered[int(0.5 * n)])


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


def mean_squared_discrepancy(learner, samples: Samples, labels) -> float:
    """beta_r: the learner's mean ||pi(s) - pi*(s)||^2 (scaled l2 squared) over ``samples``."""
    if not len(samples):
        return 0.0
    output = learner.predict(samples)
    return float(np.mean(scaled_l2(output.actions, samples.actions, labels) ** 2))


# ------------------------------------------------------------------------- Q_risk


DRIVE_FIELDS = ("frames", "speeds", "actions", "car", "left_road")
"""What Q_risk keeps of a drive (rollout.OwnDrive's fields, one row per step in the order driven:
observation, executed action, which car, whether the step left the road)."""


def drive_of(frames, speeds, actions, car, left_road) -> OwnDrive:
    return OwnDrive(None, None, actions=np.asarray(actions), frames=np.asarray(frames),
                    speeds=np.asarray(speeds), car=np.asarray(car),
                    left_road=np.asarray(left_road, bool))


def drive_tail(drive: OwnDrive, count: int) -> OwnDrive:
    """The last ``count`` steps of ``drive`` (a car's earlier steps dropped)."""
    cut = slice(max(len(drive.car) - count, 0), None)
    return drive_of(*(getattr(drive, name)[cut] for name in DRIVE_FIELDS))


class RiskBuffer:
    """Q_risk's data: the drives it learns from, oldest first, at most ``limit`` steps in all
    (``algo.risk_buffer``)."""

    def __init__(self, limit: int):
        self.limit = limit
        self.drives: list[OwnDrive] = []

    def add(self, drive: OwnDrive) -> None:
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
        return self.values(self.inputs(self.features(frames, speeds), actions)).double().numpy()


class TwinQ(nn.Module):
    """``count`` Q networks (the reference's q1, q2) as one batched MLP: (in, hidden, hidden, 1)
    with ReLU and a sigmoid output (its MLPQFunction); forward gives (count, B). Batched so one
    update costs a handful of kernel calls instead of a few dozen."""

    def __init__(self, width: int, hidden: int, generator: torch.Generator, count: int = 2):
        super().__init__()
        sizes = [width, hidden, hidden, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
            layer = torch.empty(count, n_in, n_out)
            for k in range(count):  # Kaiming-uniform, as learning.model.init_weights
                nn.init.kaiming_uniform_(layer[k].T, nonlinearity="relu", generator=generator)
            self.weights.append(nn.Parameter(layer))
            self.biases.append(nn.Parameter(torch.zeros(count, 1, n_out)))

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


def fit_risk_critic(learner: EnsemblePolicy, drives: list[OwnDrive], params: ThriftyParams,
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
    net = TwinQ(x.shape[1], params.risk_hidden, generator, 2 if bellman else 1)
    critic.net = net.eval()
    if not len(rows):
        return critic, failures
    if bellman:
        next_actions = np.concatenate([  # a' = the ensemble's mean action
            learner.act(frames[i:i + 256], speeds[i:i + 256]).actions
            for i in range(0, len(frames), 256)])
        x_next = critic.inputs(x[:, :-2], next_actions)[nxt]
        target = copy.deepcopy(net)
        positive = rows[reward[rows] == 1]  # rewarded transitions: the reference's pos_fraction
    else:
        positive = rows[reward[rows] == 0]  # the rarer failures
    negative = np.setdiff1d(rows, positive)
    reward_t, done_t = torch.from_numpy(reward), torch.from_numpy(done)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    net.train()
    params_now, params_target = list(net.parameters()), (
        list(target.parameters()) if bellman else [])
    for update in range(params.risk_updates):
        idx = torch.from_numpy(_batch(positive, negative, params.risk_batch,
                                      params.risk_positive_share, generator))
        q = net(x[idx])
        if bellman:
            with torch.no_grad():
                y = (reward_t[idx] + params.gamma * (1 - done_t[idx])
                     * target(x_next[idx]).min(dim=0).values)
            loss = F.mse_loss(q, y.expand_as(q), reduction="sum") / len(idx)  # q1's + q2's
        else:
            loss = F.binary_cross_entropy(q[0], reward_t[idx])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if bellman and update % 2 == 0:  # Polyak, as the reference's every second update
            with torch.no_grad():
                torch._foreach_mul_(params_target, 0.995)
                torch._foreach_add_(params_target, params_now, alpha=0.005)
    net.eval()
    return critic, failures


# ------------------------------------------------------------------------- the algorithm


@dataclass
class ThriftyRollout:
    """What an iteration's rollout has seen so far, kept up to date by
    :meth:`ThriftyDagger.after_step`: the thresholds in force (delta_h, beta_h, eps_r; beta_h
    and eps_r None without Q_risk), the robot-driven states' doubt and Q_risk(s, pi(s)) they are
    re-estimated from after every episode, each car's steps into its episode, and the
    observations of the current round."""

    novelty: float
    risky: float | None
    safe: float | None
    doubts: list[float] = field(default_factory=list)
    risks: list[float] = field(default_factory=list)
    episode: list[int] = field(default_factory=list)
    round: tuple[np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True, eq=False)
class ThriftyPlan(Plan):
    """An iteration's starting thresholds (those of the learner's solo drive), beta_r and
    Q_risk; its :attr:`rollout` is the part the rollout updates, starting from them."""

    novelty: float
    """delta_h at the start: take over when doubt(s) exceeds it."""
    risky: float | None
    """beta_h at the start: take over when Q_risk(s, pi(s)) is below it; None without Q_risk."""
    safe: float | None
    """eps_r at the start: hand back only when Q_risk(s, pi(s)) exceeds it."""
    handback: float
    """beta_r: hand back only when ||pi(s) - pi*(s)||^2 is below it."""
    critic: RiskCritic | None = None
    """Q_risk (None: no risk rule, as before any is trained)."""
    failures: int = 0
    """The failures (steps off the road) among Q_risk's data."""
    rollout: ThriftyRollout = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "rollout", ThriftyRollout(self.novelty, self.risky, self.safe))

    def log(self) -> dict:
        return {"threshold": round(self.novelty, 6),
                "handback_threshold": round(self.handback, 6),
                "risk_threshold": round(self.risky, 6),
                "risk_failures": self.failures}


@register("thriftydagger", title="ThriftyDAgger", rank=80, cite="Hoque et al. 2021")
class ThriftyDagger(EnsembleDagger):
    Params = ThriftyParams
    rules = ("novelty", "risk")

    def __init__(self, config, params):
        super().__init__(config, params)
        self.buffer = RiskBuffer(params.risk_buffer)
        self._rollout_steps: list[tuple] = []  # (frame, speed, action, car, left_road), for Q_risk
        self._handback: float | None = None  # beta_r of the learner the next iteration drives
        self._learner: EnsemblePolicy | None = None

    def relative_cost(self) -> float:
        return float(self.params.members) + 1.0

    @property
    def target_rate(self) -> float:
        return self.config.loop.query_rate if self.calibrating else self.params.target_rate

    # -- learning: bagged members, beta_r over the training buffer ----------------------------
    def initial_learner(self, pi0, d0, generator, trained_on_d0=None):
        learner = super().initial_learner(pi0, d0, generator, trained_on_d0)
        self._set_learner(learner, d0)
        return learner

    def fit(self, samples, generator, init, epochs):
        config = self.config_for(epochs)
        previous = init.members if init is not None else [None] * self.params.members
        members = []
        for g, member in zip(member_generators(generator, len(previous)), previous,
                             strict=True):
            data = (samples.take(bootstrap_indices(len(samples), g)) if self.params.bootstrap
                    else samples)
            members.append(train_policy(data, config, g, member).policy)
        learner = EnsemblePolicy(members, config.labels)
        self._set_learner(learner, samples)
        return learner

    def resumed(self, learner, samples):
        self._set_learner(learner, samples)

    def _set_learner(self, learner: EnsemblePolicy, samples: Samples) -> None:
        """The learner the next iteration drives (Q_risk's a' and features), and its beta_r
        over its training buffer ``samples``."""
        self._learner = learner
        self._handback = mean_squared_discrepancy(learner, samples, self.config.labels)

    # -- before the rollout: Q_risk and the starting thresholds -------------------------------
    def begin_iteration(self, iteration, validation, own_drive=None,
                        generator=None) -> ThriftyPlan:
        if self._rollout_steps:
            self.buffer.add(drive_of(*zip(*self._rollout_steps, strict=True)))
            self._rollout_steps = []
        drive = own_drive(keep_observations=True)
        self.buffer.add(drive_of(*(getattr(drive, name) for name in DRIVE_FIELDS)))
        critic, failures = fit_risk_critic(self._learner, self.buffer.drives, self.params,
                                           self.params.episode_steps, generator)
        q = critic(drive.frames, drive.speeds, drive.actions)
        novelty, risky, safe = episode_thresholds(drive.doubt, q, self.target_rate, minimum=0)
        return ThriftyPlan(novelty, risky, safe, self._handback, critic, failures)

    # -- the rollout ---------------------------------------------------------------------------
    def round_risk(self, frames, speeds, output, plan: ThriftyPlan):
        plan.rollout.round = frames, speeds
        if plan.critic is None:
            return None
        return plan.critic(frames, speeds, output.actions)

    def decide(self, step: StepView, plan: ThriftyPlan) -> Decision:
        now = plan.rollout
        rule = ""
        if not step.expert_in_control:
            doubt = np.inf if step.doubt is None else step.doubt
            if doubt > now.novelty:
                rule = "novelty"
            elif step.risk is not None and now.risky is not None and step.risk < now.risky:
                rule = "risk"
            else:
                return Decision(expert_drives=False, query=False)
        error = float(scaled_l2(step.action, step.expert_action(), self.config.labels))
        back = error**2 < plan.handback and (
            step.risk is None or now.safe is None or step.risk > now.safe)
        return Decision(expert_drives=True, query=True, hand_back=back, rule=rule)

    def after_step(self, car, step, decision, action, left_road, plan: ThriftyPlan):
        """Keep a robot-driven state's doubt and Q_risk for the thresholds and the step for
        Q_risk; at an episode's end, re-estimate the plan's thresholds."""
        now = plan.rollout
        if not step.expert_in_control:
            now.doubts.append(np.inf if step.doubt is None else step.doubt)
            if step.risk is not None:
                now.risks.append(step.risk)
        if now.round is not None:
            frames, speeds = now.round
            self._rollout_steps.append((frames[car], speeds[car], np.asarray(action, np.float64),
                                        car, bool(left_road)))
        if car >= len(now.episode):
            now.episode.extend([0] * (car + 1 - len(now.episode)))
        now.episode[car] += 1
        if left_road or now.episode[car] >= self.params.episode_steps:
            now.episode[car] = 0
            risks = now.risks if plan.critic is not None else None
            update = episode_thresholds(now.doubts, risks, self.target_rate)
            if update is not None:
                novelty, risky, safe = update
                now.novelty = novelty
                if risky is not None:
                    now.risky, now.safe = risky, safe
