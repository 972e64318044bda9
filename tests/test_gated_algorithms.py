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
from sdagger_cli.algorithms.base import Algorithm, Decision, OwnDrive, StepView
from sdagger_cli.algorithms.thriftydagger import UNKNOWN, RiskCritic, horizon_outcomes
from sdagger_cli.config.load import load_config, parse_params
from sdagger_cli.labels import CLASS_NAMES, SAFE
from sdagger_cli.learning.policy import PolicyOutput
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

    def heading_at(self, s: float) -> float:
        return 0.0


@dataclass
class FakeCar:
    """What StepView.tracking_error reads: the car's state and its track."""

    lateral: float = 0.0
    course_deg: float = 0.0

    @property
    def state(self) -> CarState:
        course = math.radians(self.course_deg)
        return CarState(0.0, self.lateral, course, 10.0, 5.0, self.lateral, course)

    track = StraightTrack()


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


@pytest.mark.parametrize("lateral, course_deg, takes_over", [
    (0.0, 0.0, False), (0.21, 0.0, False), (-0.21, 0.9, False),
    (0.23, 0.0, True), (-0.23, 0.0, True), (0.0, 1.1, True), (0.0, -1.1, True),
])
def test_hgdagger_takes_over_beyond_the_experts_unsafe_offsets(lateral, course_deg, takes_over):
    algo = make("hgdagger")
    view = step(car=FakeCar(lateral, course_deg))
    decision = algo.decide(view)
    assert decision == (Decision(True, True) if takes_over else LEARNER)
    assert view.expert_consulted  # the expert watched, either way


@pytest.mark.parametrize("lateral, course_deg, hands_back", [
    (0.15, 0.0, False), (0.0, 0.7, False), (0.3, 0.0, False),
    (0.10, 0.4, True), (-0.05, -0.2, True),
])
def test_hgdagger_keeps_control_until_recovered(lateral, course_deg, hands_back):
    algo = make("hgdagger")
    decision = algo.decide(step(car=FakeCar(lateral, course_deg), in_control=True))
    assert decision == Decision(True, True, hand_back=hands_back)


def test_hgdagger_between_the_thresholds_the_driver_stays_who_it_was():
    algo = make("hgdagger")
    car = FakeCar(0.15, 0.0)  # beyond hand-back, within take-over
    assert algo.decide(step(car=car, in_control=False)) == LEARNER
    assert algo.decide(step(car=car, in_control=True)).expert_drives


def test_hgdagger_thresholds_are_checked():
    cls = get_algorithm("hgdagger")
    with pytest.raises(Exception, match="handback_lateral_m"):
        parse_params(cls.Params, {"handback_lateral_m": 0.5}, cls.name)
    with pytest.raises(Exception, match="takeover_course_deg"):
        parse_params(cls.Params, {"takeover_course_deg": 0.0}, cls.name)


# ------------------------------------------------------------------------------ LazyDAgger


def lazy(params=None):
    algo = make("lazydagger", params)
    assert algo.begin_iteration(1, {}) == {"threshold": 0.5, "handback_threshold": 0.25}
    return algo


@pytest.mark.parametrize("p_safe, takes_over", [(0.9, False), (0.51, False), (0.49, True),
                                                (0.1, True)])
def test_lazydagger_switches_to_the_expert_when_the_classifier_says_unsafe(p_safe, takes_over):
    expert = Expert1()
    decision = lazy().decide(step(p_safe=p_safe, steering_deg=1.0, expert=expert))
    assert (decision.expert_drives, decision.query) == (takes_over, takes_over)
    assert expert.calls == int(takes_over)  # no expert call to decide
    assert not decision.hand_back


def test_lazydagger_hysteresis_the_expert_keeps_control_while_the_discrepancy_is_large():
    """In control, the classifier no longer counts: P(safe) = 0.99, but ||pi - pi*|| = 0.4
    (0.2 deg) is above sqrt(tau_auto) * tau_safe = 0.25: the expert keeps driving."""
    decision = lazy().decide(step(p_safe=0.99, steering_deg=0.2, in_control=True))
    assert decision.expert_drives and decision.query and not decision.hand_back
    assert decision.executed is not None  # noise while the expert drives


def test_lazydagger_hysteresis_the_expert_hands_back_once_the_discrepancy_is_small():
    """In control with P(safe) = 0.01 (the classifier still says unsafe), ||pi - pi*|| = 0.2
    < 0.25: the expert hands back, executing its clean action on the hand-back step."""
    decision = lazy().decide(step(p_safe=0.01, steering_deg=0.1, in_control=True))
    assert decision == Decision(True, True, hand_back=True)
    # and on the hand-over step itself, a learner already close enough hands straight back
    decision = lazy().decide(step(p_safe=0.01, steering_deg=0.1, in_control=False))
    assert decision == Decision(True, True, hand_back=True)


def test_lazydagger_noise_is_gaussian_in_scaled_units_and_optional():
    algo = lazy()
    rng = np.random.default_rng(3)
    clean = np.array([0.0, 10.0])
    noisy = np.array([algo.noisy(clean, rng) for _ in range(4000)])
    # scaled units (labels.action_scale): 2 per degree of steering, 0.5 per m/s of speed
    steering, speed = np.degrees(noisy[:, 0]) * 2.0, (noisy[:, 1] - 10.0) * 0.5
    for scaled in (steering, speed):
        assert np.std(scaled) == pytest.approx(0.5, rel=0.05)
        assert abs(np.mean(scaled)) < 0.03
    off = lazy({"noise": False}).decide(step(p_safe=0.1, steering_deg=1.0))
    assert off == Decision(True, True)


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


def thrifty(novelty=0.5, handback=0.3, risky=0.2, safe=0.6):
    algo = make("thriftydagger")
    algo._novelty, algo._handback_l2, algo._risky, algo._safe = novelty, handback, risky, safe
    algo._critic = object()
    return algo


@pytest.mark.parametrize("doubt, risk, takes_over", [
    (0.1, 0.9, False),   # familiar and safe
    (0.6, 0.9, True),    # novel
    (0.1, 0.1, True),    # risky
    (0.1, None, False),  # risk rule off this iteration, familiar
])
def test_thriftydagger_takes_over_on_novelty_or_risk(doubt, risk, takes_over):
    expert = Expert1()
    decision = thrifty().decide(step(doubt=doubt, risk=risk, steering_deg=1.0, expert=expert))
    assert (decision.expert_drives, decision.query) == (takes_over, takes_over)
    assert expert.calls == int(takes_over)


@pytest.mark.parametrize("steering_deg, risk, hands_back", [
    (0.05, 0.9, True),   # ||pi - pi*|| = 0.1 < 0.3 and Q above the median
    (0.05, 0.5, False),  # agrees, but Q below the median
    (0.5, 0.9, False),   # safe, but ||pi - pi*|| = 1.0
])
def test_thriftydagger_hands_back_when_the_learner_agrees_and_the_state_is_safe(
        steering_deg, risk, hands_back):
    decision = thrifty().decide(step(doubt=0.9, risk=risk, steering_deg=steering_deg,
                                     in_control=True))
    assert decision == Decision(True, True, hand_back=hands_back)


class FakeDrive:
    """An own drive of 400 car-steps: doubt 0..1 evenly, frames black, or white when the car
    is about to leave the road (every 40th step, car 0 only)."""

    def __init__(self, failures: bool, config):
        n = 400
        roi = config.camera.roi_height, config.camera.roi_width
        self.drive = OwnDrive(np.tile(probs(0.9), (n, 1)), np.linspace(0, 1, n),
                              actions=np.tile([0.0, 10.0], (n, 1)),
                              frames=np.zeros((n, *roi, 3), np.uint8),
                              speeds=np.full((n, config.env.speed_history), 10.0, np.float32),
                              car=np.arange(n) % 2, left_road=np.zeros(n, bool))
        if failures:
            self.drive.left_road[np.arange(38, n, 40)] = True
            near = horizon_outcomes(self.drive.car, self.drive.left_road, 30) == 0
            self.drive.frames[near] = 255

    def __call__(self, keep_observations=False):
        assert keep_observations
        return self.drive


def test_thriftydagger_thresholds_follow_the_target_rate_and_skip_risk_without_failures():
    algo = make("thriftydagger", {"target_rate": 0.05})
    info = algo.begin_iteration(1, {"mean_l2": 0.3}, FakeDrive(False, algo.config),
                                torch.Generator().manual_seed(0))
    assert info["threshold"] == pytest.approx(np.quantile(np.linspace(0, 1, 400), 0.95))
    assert info["handback_threshold"] == 0.3
    assert info["risk_failures"] == 0 and info["risk_threshold"] is None
    assert algo.round_risk(None, None, None) is None


def test_thriftydagger_learns_the_risk_of_states_that_leave_the_road():
    algo = make("thriftydagger", {"target_rate": 0.05, "risk_epochs": 15})
    fake = FakeDrive(True, algo.config)
    info = algo.begin_iteration(1, {"mean_l2": 0.3}, fake, torch.Generator().manual_seed(0))
    drive = fake.drive
    near = horizon_outcomes(drive.car, drive.left_road, 30) == 0
    assert info["risk_failures"] == int(near.sum()) > 0
    q = algo.round_risk(drive.frames, drive.speeds, PolicyOutput(
        drive.actions[:, 0], drive.actions[:, 1], drive.class_probs))
    assert q[near].max() < 0.5 < q[~near].min()  # the white frames are the risky ones
    assert info["risk_threshold"] == pytest.approx(np.quantile(q, 0.05), abs=1e-6)


def test_risk_critic_is_reproducible_for_a_generator():
    config = load_config(["experiment=smoke"], algo="thriftydagger")
    drive = FakeDrive(True, config).drive
    outcomes = (horizon_outcomes(drive.car, drive.left_road, 30) != 0).astype(int)

    def fitted():
        critic = RiskCritic.fit(drive.frames, drive.speeds, drive.actions, outcomes, config,
                                torch.Generator().manual_seed(4), 1, 0.1)
        return critic(drive.frames[:8], drive.speeds[:8], drive.actions[:8])

    np.testing.assert_array_equal(fitted(), fitted())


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
    ("hgdagger", {"offset_deg": 2.0}),
    ("lazydagger", {"offset_deg": 2.0, "p_safe": 0.1}),
    ("thriftydagger", {"offset_deg": 2.0, "doubt": 1.0}),
])
def test_each_gated_algorithm_spends_exactly_the_budget(env, algo, learner):
    algorithm = make(algo, None, "loop.rollout_cars=1")
    if algo == "thriftydagger":
        algorithm._novelty, algorithm._handback_l2 = 0.5, 0.3
        algorithm._critic = algorithm._risky = algorithm._safe = None
    else:
        algorithm.begin_iteration(1, {}, lambda **_: pytest.fail("needs no own drive"))
    samples, stats = algorithm.collect(env, DriftingLearner(env, **learner), Expert(
        env.track, algorithm.config.expert), 12, np.random.default_rng(0), 2000)
    assert stats.queries == 12 == len(samples) and not stats.capped
    assert stats.expert_calls == (stats.steps - stats.queries if algo == "hgdagger" else 0)


class Holding(Algorithm):
    """Takes over at step 1, hands back at step 3; records what each step saw."""

    def __init__(self, config):
        super().__init__(config, None)
        self.n, self.seen = 0, []

    def decide(self, view):
        self.seen.append(view.expert_in_control)
        self.n += 1
        if self.n == 2 or (view.expert_in_control and self.n < 4):
            return Decision(True, True, hand_back=self.n == 4 - 1)
        return Decision(False, False)


def test_the_expert_keeps_the_car_until_it_hands_back(env):
    algo = Holding(load_config(["experiment=smoke", "loop.rollout_cars=1"]))
    _, stats = algo.collect(env, DriftingLearner(env, 0.0), Expert(env.track, algo.config.expert),
                            100, np.random.default_rng(0), 6)
    assert algo.seen == [False, False, True, False, False, False]
    assert stats.queries == 2 and stats.handovers == 2
