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
(learning.members.bootstrap_indices, drawn from the member's seed), as their ``num_nets``
loop.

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

Under ``loop.protocol=budget`` (algorithms.budget) novelty and risk become one score
(:func:`novelty_risk_rank`): each state's rank among the learner's solo drive of the iteration
(the states its starting thresholds are quantiles of), its doubt's for novelty and one minus
its Q_risk's for risk, the larger of the two. The reference's gate is that score above 1 -
alpha_h (both rules at one rate), so the budget gate's running threshold on it chooses alpha_h
to spend T, where the reference fixes it and re-estimates the quantiles each episode. The
hand-back is the reference's: the expert drives until it, every state labelled and counted
against T (:attr:`Algorithm.budget_interventions`), eps_r re-estimated after every episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sdagger_cli.algorithms import register
from sdagger_cli.algorithms.base import LearnerParams
from sdagger_cli.algorithms.ensembledagger import EnsembleDagger
from sdagger_cli.algorithms.thrifty_rules import (
    episode_thresholds,
    mean_squared_discrepancy,
    novelty_risk_rank,
)
from sdagger_cli.algorithms.types import Decision, Plan, StepView
from sdagger_cli.config.ranges import check_choice, check_ranges, ranged
from sdagger_cli.data.drives import SoloDrive
from sdagger_cli.data.samples import Samples
from sdagger_cli.labels import scaled_l2
from sdagger_cli.learning.policy import EnsemblePolicy
from sdagger_cli.learning.risk import (
    DRIVE_FIELDS,
    RiskBuffer,
    RiskCritic,
    drive_of,
    fit_risk_critic,
)

RISK_TARGETS = ("bellman", "horizon")


@dataclass
class ThriftyParams(LearnerParams):
    members: int = ranged(5, 2, 64)
    """The ensemble's size (the reference's ``num_nets``), in [2, 64]."""
    target_rate: float = ranged(0.01, 0.0, 0.5, lo_open=True, hi_open=True)
    """alpha_h, in (0, 0.5): the share of robot-driven states each take-over rule would flag
    (--targetrate)."""
    episode_steps: int = ranged(100, 1, 1_000_000)
    """An episode's steps per car (10 s), in [1, 1e6]; it ends earlier when the car leaves the
    road."""
    bootstrap: bool = True
    """Bag the members (algorithms.base.LearnerParams): each retraining fits member k on a
    bootstrap resample of D_i, as the reference does."""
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
        check_choice("algo.risk_target", self.risk_target, RISK_TARGETS)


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
    solo_doubts: np.ndarray | None = None
    """The solo drive's doubts, ascending: what the budget-matched score ranks novelty in."""
    solo_risks: np.ndarray | None = None
    """The solo drive's Q_risk(s, pi(s)), ascending (None without Q_risk)."""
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
    budget_interventions = True

    def __init__(self, config, params):
        super().__init__(config, params)
        self.buffer = RiskBuffer(params.risk_buffer)
        self._rollout_steps: list[tuple] = []  # (frame, speed, action, car, left_road), for Q_risk
        self._solo_drive: SoloDrive | None = None  # the solo drive this iteration added
        self._handback: float | None = None  # beta_r of the learner the next iteration drives
        self._learner: EnsemblePolicy | None = None

    def relative_cost(self) -> float:
        return super().relative_cost() + 1.0  # the members, and Q_risk

    @property
    def target_rate(self) -> float:
        return self.config.loop.query_rate if self.calibrating else self.params.target_rate

    # -- learning: bagged members, beta_r over the training buffer ----------------------------
    def initial_learner(self, pi0, d0, generator, trained_on_d0=None):
        learner = super().initial_learner(pi0, d0, generator, trained_on_d0)
        self._set_learner(learner, d0)
        return learner

    def fit(self, samples, generator, init, epochs):
        learner = super().fit(samples, generator, init, epochs)
        self._set_learner(learner, samples)
        return learner

    def resumed(self, learner, samples):
        self._set_learner(learner, samples)

    # -- what it keeps across iterations: Q_risk's data, saved per iteration ------------------
    def iteration_state(self) -> dict[str, np.ndarray]:
        """The iteration's solo drive (added to the buffer at its start) and its interactive
        transitions (added at the next iteration's): replayed in order, they rebuild the
        buffer exactly (:meth:`restore`)."""
        rollout = self._pending_rollout()
        state = {f"drive_{name}": getattr(self._solo_drive, name) for name in DRIVE_FIELDS}
        if rollout is not None:
            state |= {f"rollout_{name}": getattr(rollout, name) for name in DRIVE_FIELDS}
        return state

    def restore(self, states: list[dict[str, np.ndarray]]) -> None:
        """The buffer and the pending transitions as the uninterrupted run had them after the
        last of ``states`` (:meth:`iteration_state` of iterations 1..k)."""
        self.buffer = RiskBuffer(self.params.risk_buffer)
        self._rollout_steps = []
        for state in states:
            self._flush_rollout()
            self.buffer.add(drive_of(*(state[f"drive_{name}"] for name in DRIVE_FIELDS)))
            rollout = [state.get(f"rollout_{name}") for name in DRIVE_FIELDS]
            self._rollout_steps = (list(zip(*rollout, strict=True))
                                   if rollout[0] is not None else [])

    def _pending_rollout(self) -> SoloDrive | None:
        """The interactive transitions not yet in the buffer, as one drive (None: none)."""
        if not self._rollout_steps:
            return None
        return drive_of(*zip(*self._rollout_steps, strict=True))

    def _flush_rollout(self) -> None:
        """Add the pending transitions to the buffer (at an iteration's start)."""
        rollout = self._pending_rollout()
        if rollout is not None:
            self.buffer.add(rollout)
        self._rollout_steps = []

    def _set_learner(self, learner: EnsemblePolicy, samples: Samples) -> None:
        """The learner the next iteration drives (Q_risk's a' and features), and its beta_r
        over its training buffer ``samples``."""
        self._learner = learner
        self._handback = mean_squared_discrepancy(learner, samples, self.config.labels)

    # -- before the rollout: Q_risk and the starting thresholds -------------------------------
    def begin_iteration(self, iteration, validation, solo_drive=None,
                        generator=None) -> ThriftyPlan:
        self._flush_rollout()
        drive = solo_drive(keep_observations=True)
        self._solo_drive = drive_of(*(getattr(drive, name) for name in DRIVE_FIELDS))
        self.buffer.add(self._solo_drive)
        critic, failures = fit_risk_critic(self._learner, self.buffer.drives, self.params,
                                           self.params.episode_steps, generator)
        q = critic(drive.frames, drive.speeds, drive.actions)
        novelty, risky, safe = episode_thresholds(drive.doubt, q, self.target_rate, minimum=0)
        return ThriftyPlan(novelty, risky, safe, self._handback, critic, failures,
                           np.sort(np.asarray(drive.doubt, np.float64)),
                           None if q is None else np.sort(np.asarray(q, np.float64)))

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
        return self.intervene(step, plan, rule)

    def intervene(self, step: StepView, plan: ThriftyPlan, rule: str) -> Decision:
        """The expert drives and labels the state; it hands back when ||pi - pi*||^2 < beta_r
        and Q_risk(s, pi(s)) > eps_r."""
        error = float(scaled_l2(step.action, step.expert_action(), self.config.labels))
        back = error**2 < plan.handback and (
            step.risk is None or plan.rollout.safe is None or step.risk > plan.rollout.safe)
        return Decision(expert_drives=True, query=True, hand_back=back, rule=rule)

    def gate_score(self, step: StepView, plan: ThriftyPlan) -> float:
        """Budget-matched: :func:`novelty_risk_rank` against the solo drive."""
        return self._rank(step, plan)[0]

    def budget_decision(self, step: StepView, plan: ThriftyPlan, query: bool) -> Decision:
        """Not queried: the learner drives on. Queried: the expert takes over, the take-over
        counted under the rule of the larger rank; an intervention in progress goes on until
        the reference's hand-back."""
        if not query:
            return Decision(expert_drives=False, query=False)
        rule = "" if step.expert_in_control else self._rank(step, plan)[1]
        return self.intervene(step, plan, rule)

    def _rank(self, step: StepView, plan: ThriftyPlan) -> tuple[float, str]:
        doubt = np.inf if step.doubt is None else step.doubt
        risk = None if plan.critic is None else step.risk
        return novelty_risk_rank(doubt, risk, plan.solo_doubts, plan.solo_risks)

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
