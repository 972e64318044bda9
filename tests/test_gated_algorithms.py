"""The gated algorithms beyond the paper (HG-DAgger, LazyDAgger, ThriftyDAgger) on constructed
cases: a state where each must hand over, one where it must not, the hand-back in both
directions, and, through the shared collection loop on the real train track, the budget and
the expert's hold on the car between steps."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from sdagger_cli.algorithms import get_algorithm
from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.hgdagger import unsafe_rule
from sdagger_cli.algorithms.lazydagger import LazyPlan
from sdagger_cli.algorithms.rollout import collect
from sdagger_cli.algorithms.thrifty_rules import episode_thresholds
from sdagger_cli.algorithms.thriftydagger import ThriftyPlan
from sdagger_cli.algorithms.types import Decision, Plan, StepView
from sdagger_cli.config.load import load_config, parse_params
from sdagger_cli.data.drives import SoloDrive
from sdagger_cli.data.samples import Samples
from sdagger_cli.labels import CLASS_NAMES, SAFE
from sdagger_cli.learning.members import bootstrap_indices
from sdagger_cli.learning.policy import EnsemblePolicy, PolicyOutput
from sdagger_cli.learning.risk import (
    UNKNOWN,
    RiskBuffer,
    bellman_targets,
    drive_of,
    episode_transitions,
    horizon_outcomes,
)
from sdagger_cli.learning.train import holdout_split, untrained_policy
from sdagger_cli.sim.env import edge_margin, tracking_error
from sdagger_cli.sim.expert import CarState, Expert
from sdagger_cli.sim.fleet import make_env

HR = CLASS_NAMES.index("HR")


def make(algo: str, params: dict | None = None, *overrides: str):
    cls = get_algorithm(algo)
    config = load_config(["experiment=smoke", *overrides], algo=algo)
    return cls(config, parse_params(cls.Params, params or {}, cls.name))


def probs(p_safe: float) -> np.ndarray:
    out = np.full(len(CLASS_NAMES), (1.0 - p_safe) / (len(CLASS_NAMES) - 1))
    out[SAFE] = p_safe
    return out


@dataclass
class StraightTrack:
    """A road heading east everywhere: the course error is the course itself."""

    width: float = 7.0

    def heading_at(self, s: float) -> float:
        return 0.0


@dataclass
class FakeCar:
    """A car as StepView watches it (algorithms.types.Watched): its state on a straight track,
    measured by the simulator's own geometry (sim.env.edge_margin, tracking_error)."""

    lateral: float = 0.0
    course_deg: float = 0.0
    speed: float = 10.0

    @property
    def state(self) -> CarState:
        course = math.radians(self.course_deg)
        return CarState(0.0, self.lateral, course, self.speed, 5.0, self.lateral, course)

    track = StraightTrack()

    def edge_margin(self) -> tuple[float, float]:
        return edge_margin(self.state, self.track)

    def tracking_error(self) -> tuple[float, float]:
        return tracking_error(self.state, self.track)


class Expert1:
    """The expert's action for a StepView: steering 0, speed 10 m/s; counts calls."""

    def __init__(self):
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return (0.0, 10.0)


def step(p_safe=0.9, steering_deg=0.0, speed=10.0, doubt=None, in_control=False, risk=None,
         car=None, seed=0, expert=None) -> StepView:
    out = PolicyOutput(np.array([math.radians(steering_deg)]), np.array([speed]),
                       probs(p_safe)[None], None if doubt is None else np.array([doubt]))
    return StepView(out, expert or Expert1(), np.random.default_rng(seed), car or FakeCar(),
                    in_control, risk)


LEARNER, EXPERT = Decision(False, False), Decision(True, True)


# ------------------------------------------------------------------------------ HG-DAgger


def test_edge_margin_is_the_distance_to_the_nearer_edge_and_the_time_to_the_one_ahead():
    view = step(car=FakeCar(1.0, 0.0))
    assert view.edge_margin() == (2.5, math.inf) and view.expert_consulted
    # 10 m/s at 30 deg to the left: 5 m/s of drift, 2.5 m to the left edge
    assert step(car=FakeCar(1.0, 30.0)).edge_margin() == pytest.approx((2.5, 0.5))
    # heading right from 1 m left of the centreline: 4.5 m to the right edge
    assert step(car=FakeCar(1.0, -30.0)).edge_margin() == pytest.approx((2.5, 0.9))


@pytest.mark.parametrize("margin, seconds, rule", [
    (3.5, math.inf, ""), (1.6, 2.1, ""), (1.4, math.inf, "margin"), (1.4, 0.5, "margin"),
    (3.0, 1.9, "heading"),
])
def test_hgdagger_rule_is_the_safety_margin(margin, seconds, rule):
    params = get_algorithm("hgdagger").Params()
    assert (params.takeover_margin_m, params.takeover_horizon_s) == (1.5, 2.0)
    assert unsafe_rule(margin, seconds, params) == rule


@pytest.mark.parametrize("lateral, course_deg, rule", [
    (0.0, 0.0, ""),
    (0.07, 1.0, ""),          # the expert's own error (0.04-0.07 m): no longer a take-over
    (0.22, 1.0, ""),          # the old gate's thresholds: far from any edge
    (1.9, 0.0, ""),           # 1.6 m from the edge, running parallel
    (-2.1, 0.0, "margin"),    # 1.4 m from the right edge
    (0.0, 10.0, ""),          # 1.74 m/s of drift: the edge in 2.02 s, just beyond
    (0.0, 11.0, "heading"),   # 1.91 m/s of drift: the left edge in 1.83 s
    (1.5, 6.0, "heading"),    # 2 m to go at 1.05 m/s: 1.9 s
])
def test_hgdagger_takes_over_when_the_car_is_near_or_heading_for_the_edge(lateral, course_deg,
                                                                          rule):
    algo = make("hgdagger")
    view = step(car=FakeCar(lateral, course_deg))
    decision = algo.decide(view, algo.begin_iteration(1, {}, None))
    assert decision == (Decision(True, True, rule=rule) if rule else LEARNER)
    assert view.expert_consulted  # the expert watched, either way


@pytest.mark.parametrize("lateral, course_deg, hands_back", [
    (1.2, 0.0, False),   # 2.3 m from the edge: not yet 2.5
    (0.5, 12.0, False),  # central, but heading for the edge within 2 s
    (0.9, 0.0, True), (-0.3, -2.0, True),
])
def test_hgdagger_keeps_control_until_recovered(lateral, course_deg, hands_back):
    algo = make("hgdagger")
    decision = algo.decide(step(car=FakeCar(lateral, course_deg), in_control=True), Plan())
    assert decision == Decision(True, True, hand_back=hands_back)


def test_hgdagger_between_the_thresholds_the_driver_stays_who_it_was():
    algo = make("hgdagger")
    car = FakeCar(1.5, 0.0)  # 2 m from the edge: beyond hand-back, within take-over
    assert algo.decide(step(car=car, in_control=False), Plan()) == LEARNER
    assert algo.decide(step(car=car, in_control=True), Plan()).expert_drives


def test_hgdagger_thresholds_are_checked():
    cls = get_algorithm("hgdagger")
    with pytest.raises(Exception, match="handback_margin_m"):
        parse_params(cls.Params, {"handback_margin_m": 1.0}, cls.name)
    with pytest.raises(Exception, match="takeover_horizon_s"):
        parse_params(cls.Params, {"takeover_horizon_s": 0.0}, cls.name)


# ------------------------------------------------------------------------------ LazyDAgger


def lazy(params=None):
    return make("lazydagger", params)


def lazy_decides(view: StepView, params=None) -> Decision:
    """LazyDAgger's decision at ``view`` under its plan of an iteration (the paper protocol:
    switch at P(unsafe) > 0.5, switch back below 0.25)."""
    algo = lazy(params)
    plan = algo.begin_iteration(1, {}, None)
    assert plan == LazyPlan(0.5, 0.25)
    assert plan.log() == {"threshold": 0.5, "handback_threshold": 0.25}
    return algo.decide(view, plan)


@pytest.mark.parametrize("p_safe, takes_over", [(0.9, False), (0.51, False), (0.49, True),
                                                (0.1, True)])
def test_lazydagger_switches_to_the_expert_when_the_classifier_says_unsafe(p_safe, takes_over):
    expert = Expert1()
    decision = lazy_decides(step(p_safe=p_safe, steering_deg=1.0, expert=expert))
    assert (decision.expert_drives, decision.query) == (takes_over, takes_over)
    assert expert.calls == int(takes_over)  # no expert call to decide
    assert not decision.hand_back


def test_lazydagger_hysteresis_the_expert_keeps_control_while_the_discrepancy_is_large():
    """In control, the classifier no longer counts: P(safe) = 0.99, but ||pi - pi*|| = 0.4
    (0.2 deg) is above sqrt(tau_auto) * tau_safe = 0.25: the expert keeps driving."""
    decision = lazy_decides(step(p_safe=0.99, steering_deg=0.2, in_control=True))
    assert decision == Decision(True, True)  # the reference's default: no noise
    noisy = lazy_decides(step(p_safe=0.99, steering_deg=0.2, in_control=True), {"noise": True})
    assert noisy.expert_drives and noisy.executed is not None  # the variant's noise


def test_lazydagger_hysteresis_the_expert_hands_back_once_the_discrepancy_is_small():
    """In control with P(safe) = 0.01 (the classifier still says unsafe), ||pi - pi*|| = 0.2
    < 0.25: the expert hands back, executing its clean action on the hand-back step."""
    decision = lazy_decides(step(p_safe=0.01, steering_deg=0.1, in_control=True))
    assert decision == Decision(True, True, hand_back=True)
    # and on the hand-over step itself, a learner already close enough hands straight back
    decision = lazy_decides(step(p_safe=0.01, steering_deg=0.1, in_control=False))
    assert decision == Decision(True, True, hand_back=True, rule="classifier")


def test_lazydagger_noise_is_gaussian_in_scaled_units_and_optional():
    assert not get_algorithm("lazydagger").Params().noise  # the reference's noise 0
    algo = lazy({"noise": True})
    rng = np.random.default_rng(3)
    clean = np.array([0.0, 10.0])
    noisy = np.array([algo.noisy(clean, rng) for _ in range(4000)])
    # scaled units (labels.action_scale): 2 per degree of steering, 0.5 per m/s of speed
    steering, speed = np.degrees(noisy[:, 0]) * 2.0, (noisy[:, 1] - 10.0) * 0.5
    for scaled in (steering, speed):
        assert np.std(scaled) == pytest.approx(0.5, rel=0.05)
        assert abs(np.mean(scaled)) < 0.03
    off = lazy_decides(step(p_safe=0.1, steering_deg=1.0), {"noise": False})
    assert off == Decision(True, True, rule="classifier")


def test_lazydagger_class_head_learns_on_d0_only_by_default():
    algo = lazy()
    d0 = algo.config.data.d0_samples
    n = d0 + 100
    train = algo.config.train
    held = holdout_split(n, train.class_holdout, train.holdout_block)[1]
    rows = algo.class_rows(n)
    assert len(rows) and rows.max() < d0  # D0's held-out blocks, nothing interactive
    assert rows.tolist() == [i for i in held if i < d0]
    assert lazy({"classifier_data": "d0_all"}).class_rows(n).tolist() == list(range(d0))
    assert lazy({"classifier_data": "held_out"}).class_rows(n) is None  # D_i's held-out split


# ------------------------------------------------------------------------------ ThriftyDAgger


def test_horizon_outcomes_of_a_constructed_drive():
    # one car: steps 0..4, step 3 leaves the road (the car restarts), step 4 starts anew
    outcomes = horizon_outcomes([0, 0, 0, 0, 0], [False, False, False, True, False], 2)
    assert outcomes.tolist() == [1, 1, 0, 0, UNKNOWN]
    # two cars interleaved as a fleet drives them; car 1 never leaves
    car = [0, 1, 0, 1, 0, 1]
    left = [False, False, False, False, True, False]
    assert horizon_outcomes(car, left, 2).tolist() == [1, 1, 0, 1, 0, UNKNOWN]
    assert horizon_outcomes(car, left, 3).tolist() == [0, 1, 0, UNKNOWN, 0, UNKNOWN]


def test_episode_transitions_of_a_constructed_drive():
    """Episodes of 3 steps; car 0 leaves the road at its 2nd step, car 1 never does."""
    car = [0, 1, 0, 1, 0, 1, 0, 1]
    left = [False, False, True, False, False, False, False, False]
    reward, done, nxt, valid = episode_transitions(car, left, 3)
    # car 0: step 0 -> 2 (failure), then a new episode: 4 -> 6, 6 drives no more
    # car 1: 1 -> 3 -> 5 (its 3rd step: a success), then 7 drives no more
    assert done.tolist() == [0, 0, 1, 0, 0, 1, 0, 0]
    assert reward.tolist() == [0, 0, 0, 0, 0, 1, 0, 0]
    assert [int(nxt[i]) for i in (0, 1, 3, 4)] == [2, 3, 5, 6]
    assert valid.tolist() == [True] * 6 + [False, False]  # time boundaries


def test_bellman_targets_on_a_constructed_trajectory():
    """A 3-step episode ending on the road: y = r + gamma (1 - d) Q(s')."""
    reward, done, nxt, _ = episode_transitions([0, 0, 0], [False] * 3, 3)
    q_next_of = np.array([0.5, 0.8, 0.0])  # Q'(s', a') at each step's successor
    y = bellman_targets(reward, done, q_next_of[nxt], 0.9)
    assert y.tolist() == pytest.approx([0.9 * 0.8, 0.9 * 0.0, 1.0])
    # a failure is 0 whatever the next state is worth
    reward, done, nxt, _ = episode_transitions([0, 0], [False, True], 3)
    assert bellman_targets(reward, done, [0.7, 0.7], 0.9).tolist() == pytest.approx([0.63, 0.0])


def test_episode_thresholds_are_the_references_order_statistics():
    doubts = np.arange(100) / 100.0
    risks = 1.0 - doubts
    assert episode_thresholds(doubts[:25], risks[:25], 0.05) is None  # 25 or fewer: none
    novelty, risky, safe = episode_thresholds(doubts, risks, 0.05)
    assert novelty == doubts[95]  # sorted(doubts)[int(0.95 * 100)]
    assert risky == pytest.approx(0.05)  # sorted(risks, reverse=True)[95]: the 5% lowest
    assert safe == pytest.approx(0.51)  # sorted(risks)[50]
    assert episode_thresholds(doubts, None, 0.05) == (doubts[95], None, None)


def test_bootstrap_indices_are_a_resample_fixed_by_the_seed():
    first = bootstrap_indices(50, torch.Generator().manual_seed(7))
    again = bootstrap_indices(50, torch.Generator().manual_seed(7))
    other = bootstrap_indices(50, torch.Generator().manual_seed(8))
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert len(first) == 50 and first.min() >= 0 and first.max() < 50
    assert np.all(np.diff(first) >= 0)  # D_i's order kept
    assert len(np.unique(first)) < 50  # drawn with replacement


def test_thriftydagger_keeps_at_most_its_buffer_oldest_steps_dropped_first():
    buffer = RiskBuffer(5)

    def drive(first: int, n: int):
        steps = np.arange(first, first + n)
        return drive_of(np.zeros((n, 1, 1, 3), np.uint8), steps[:, None], np.zeros((n, 2)),
                        np.zeros(n, int), np.zeros(n, bool))

    buffer.add(drive(0, 3))
    buffer.add(drive(3, 4))
    assert [d.speeds[:, 0].tolist() for d in buffer.drives] == [[2], [3, 4, 5, 6]]
    buffer.add(drive(7, 6))
    assert [d.speeds[:, 0].tolist() for d in buffer.drives] == [[8, 9, 10, 11, 12]]
    assert make("thriftydagger", {"risk_buffer": 5}).buffer.limit == 5


def thrifty(novelty=0.5, handback=0.09, risky=0.2, safe=0.6):
    """ThriftyDAgger and a plan with these thresholds (no Q_risk)."""
    return make("thriftydagger"), ThriftyPlan(novelty, risky, safe, handback)


@pytest.mark.parametrize("doubt, risk, rule", [
    (0.1, 0.9, ""),          # familiar and safe
    (0.6, 0.9, "novelty"),   # novel
    (0.6, 0.1, "novelty"),   # novel first, as the reference checks
    (0.1, 0.1, "risk"),      # risky
    (0.1, None, ""),         # no Q_risk, familiar
])
def test_thriftydagger_takes_over_on_novelty_or_risk(doubt, risk, rule):
    expert = Expert1()
    algo = thrifty()
    algo, plan = thrifty()
    view = step(doubt=doubt, risk=risk, steering_deg=1.0, expert=expert)
    decision = algo.decide(view, plan)
    assert (decision.expert_drives, decision.query, decision.rule) == (bool(rule),) * 2 + (rule,)
    assert expert.calls == int(bool(rule))
    algo.after_step(0, view, decision, np.zeros(2), False, plan)
    assert plan.rollout.doubts == [doubt]  # a robot-driven state: kept for the thresholds
    assert plan.rollout.risks == ([] if risk is None else [risk])


@pytest.mark.parametrize("steering_deg, risk, hands_back", [
    (0.05, 0.9, True),   # ||pi - pi*||^2 = 0.01 < 0.09 and Q above the median
    (0.05, 0.5, False),  # agrees, but Q below the median
    (0.2, 0.9, False),   # safe, but ||pi - pi*||^2 = 0.16
])
def test_thriftydagger_hands_back_when_the_learner_agrees_and_the_state_is_safe(
        steering_deg, risk, hands_back):
    algo, plan = thrifty()
    view = step(doubt=0.9, risk=risk, steering_deg=steering_deg, in_control=True)
    decision = algo.decide(view, plan)
    assert decision == Decision(True, True, hand_back=hands_back)
    algo.after_step(0, view, decision, np.zeros(2), False, plan)
    assert plan.rollout.doubts == []  # the expert drove: not a robot-driven state


def test_thriftydagger_reestimates_its_thresholds_after_every_episode():
    """30 robot-driven steps of car 0 (episodes of 10 steps): the thresholds move at the first
    episode end after more than 25 estimates (step 30), not before; from those states."""
    algo = make("thriftydagger", {"episode_steps": 10, "target_rate": 0.1})
    plan = ThriftyPlan(99.0, -1.0, 2.0, 0.0, critic=object())  # a Q_risk this iteration
    now = plan.rollout
    for k in range(30):
        view = step(doubt=k / 100, risk=1 - k / 100)
        algo.after_step(0, view, algo.decide(view, plan), np.zeros(2), False, plan)
        if k + 1 < 30:
            assert now.novelty == 99.0, k  # episodes ended at 10 and 20: too few states
    assert now.novelty == pytest.approx(0.27)  # sorted(doubts)[int(0.9 * 30)]
    assert (now.risky, now.safe) == pytest.approx((0.73, 0.86))
    # the row logs the thresholds the iteration started from
    assert (plan.novelty, plan.risky, plan.safe) == (99.0, -1.0, 2.0)
    assert plan.log()["threshold"] == 99.0
    # and a car leaving the road ends its episode at once
    now.novelty = 99.0
    view = step(doubt=0.5, risk=0.5)
    algo.after_step(1, view, algo.decide(view, plan), np.zeros(2), True, plan)
    assert now.novelty != 99.0


def ensemble(config, members=2):
    class Data:
        actions = np.tile([0.0, 10.0], (4, 1)) + np.arange(4)[:, None]
        images = np.zeros((4, config.camera.roi_height, config.camera.roi_width, 3), np.uint8)

    return EnsemblePolicy([untrained_policy(config, torch.Generator().manual_seed(k), Data)
                           for k in range(members)], config.labels)


class FakeDrive:
    """An own drive of 400 car-steps of two cars: doubt 0..1 evenly, frames black, or white
    when car 0 is within 30 steps of leaving the road (every 40th step)."""

    def __init__(self, config):
        n = 400
        roi = config.camera.roi_height, config.camera.roi_width
        self.drive = SoloDrive(np.tile(probs(0.9), (n, 1)), np.linspace(0, 1, n),
                              actions=np.tile([0.0, 10.0], (n, 1)),
                              frames=np.zeros((n, *roi, 3), np.uint8),
                              speeds=np.full((n, config.env.speed_history), 10.0, np.float32),
                              car=np.arange(n) % 2, left_road=np.zeros(n, bool))
        self.drive.left_road[np.arange(38, n, 40)] = True
        self.near = horizon_outcomes(self.drive.car, self.drive.left_road, 30) == 0
        self.drive.frames[self.near] = 255

    def __call__(self, keep_observations=False):
        assert keep_observations
        return self.drive


def thrifty_on_a_drive(params: dict, seed: int = 0):
    algo = make("thriftydagger", {"target_rate": 0.05, "risk_updates": 300, **params})
    algo.resumed(ensemble(algo.config), Samples.empty(  # the learner, on an empty D_i
        (algo.config.camera.roi_height, algo.config.camera.roi_width),
        algo.config.env.speed_history))
    fake = FakeDrive(algo.config)
    plan = algo.begin_iteration(1, {}, fake, torch.Generator().manual_seed(seed))
    drive = fake.drive
    q = algo.round_risk(drive.frames, drive.speeds, PolicyOutput(
        drive.actions[:, 0], drive.actions[:, 1], drive.class_probs), plan)
    return plan, fake, q


@pytest.mark.parametrize("target", ["bellman", "horizon"])
def test_thriftydagger_learns_q_risk_from_its_drive_failures_included(target):
    plan, fake, q = thrifty_on_a_drive({"risk_target": target})
    info = plan.log()
    assert info["risk_failures"] == int(fake.drive.left_road.sum())
    assert q[fake.near].mean() < q[~fake.near].mean()  # the white frames are the risky ones
    # the iteration starts from the drive's order statistics (the reference's formulas)
    novelty, risky, safe = episode_thresholds(fake.drive.doubt, q, 0.05, minimum=0)
    assert info["threshold"] == pytest.approx(novelty, abs=1e-6)
    assert info["risk_threshold"] == pytest.approx(risky, abs=1e-6)
    assert plan.safe == plan.rollout.safe == safe
    assert info["handback_threshold"] == 0.0  # beta_r over its (empty) training buffer
    # the same generator, the same Q_risk
    np.testing.assert_array_equal(q, thrifty_on_a_drive({"risk_target": target})[2])


# ------------------------------------------------------------------------------ the loop


@pytest.fixture(scope="module")
def env():
    return make_env("train", load_config(["experiment=smoke", "loop.rollout_cars=1"]))


class DriftingLearner:
    """Drives like the expert but steers ``offset_deg`` off, says P(safe) ``p_safe`` and has
    ``doubt``: the car drifts off the centreline."""

    device = "cpu"

    def __init__(self, env, offset_deg=2.0, p_safe=0.9, doubt=0.0):
        self.env, self.offset = env, math.radians(offset_deg)
        self.expert = Expert(env.track, load_config(["experiment=smoke"]).expert)
        self.p_safe, self.doubt = p_safe, doubt

    def act(self, frames, speeds):
        steering, speed = self.expert.act(self.env.state)
        return PolicyOutput(np.array([steering + self.offset]), np.array([speed]),
                            probs(self.p_safe)[None], np.array([self.doubt]))


@pytest.mark.parametrize("algo, learner", [
    ("hgdagger", {"offset_deg": 10.0}),
    ("lazydagger", {"offset_deg": 2.0, "p_safe": 0.1}),
    ("thriftydagger", {"offset_deg": 2.0, "doubt": 1.0}),
])
def test_each_gated_algorithm_spends_exactly_the_budget(env, algo, learner):
    algorithm = make(algo, None, "loop.rollout_cars=1")
    if algo == "thriftydagger":  # no Q_risk: the novelty rule alone
        plan = ThriftyPlan(novelty=0.5, risky=None, safe=None, handback=0.09)
    else:
        plan = algorithm.begin_iteration(1, {}, lambda **_: pytest.fail("needs no own drive"))
    decisions, decide = [], algorithm.decide

    def recording(view, plan):
        decisions.append((view.expert_in_control, decide(view, plan)))
        return decisions[-1][1]

    algorithm.decide = recording
    samples, stats = collect(algorithm, plan, env, DriftingLearner(env, **learner), Expert(
        env.track, algorithm.config.expert), 12, np.random.default_rng(0), 2000)
    assert stats.queries == 12 == len(samples) and not stats.capped
    # every take-over counted once under its rule, every hand-back once
    assert set(stats.takeovers_by_rule) == set(algorithm.rules)
    assert sum(stats.takeovers_by_rule.values()) == sum(
        d.expert_drives and not in_control for in_control, d in decisions)
    assert stats.handbacks == sum(d.hand_back for _, d in decisions)
    assert stats.expert_calls == (stats.steps - stats.queries if algo == "hgdagger" else 0)


class Holding(Algorithm):
    """Takes over at step 1, hands back at step 3; records what each step saw."""

    def __init__(self, config):
        super().__init__(config, None)
        self.n, self.seen = 0, []

    def decide(self, view, plan):
        self.seen.append(view.expert_in_control)
        self.n += 1
        if self.n == 2 or (view.expert_in_control and self.n < 4):
            return Decision(True, True, hand_back=self.n == 4 - 1)
        return Decision(False, False)


def test_the_expert_keeps_the_car_until_it_hands_back(env):
    algo = Holding(load_config(["experiment=smoke", "loop.rollout_cars=1"]))
    _, stats = collect(algo, Plan(), env, DriftingLearner(env, 0.0),
                       Expert(env.track, algo.config.expert), 100, np.random.default_rng(0), 6)
    assert algo.seen == [False, False, True, False, False, False]
    assert stats.queries == 2 and stats.handovers == 2
