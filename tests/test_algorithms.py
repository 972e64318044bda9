"""Each algorithm's decision rule on constructed cases, the registry, and the shared collection
loop (budget, expert calls, hand-overs) with stub learners on the real train track."""

from __future__ import annotations

import math
import sys
import textwrap

import numpy as np
import pytest

import sdagger_cli.algorithms as algorithms
from sdagger_cli.algorithms import (
    available,
    control_algorithms,
    get_algorithm,
    register,
    rollout,
    titles,
)
from sdagger_cli.algorithms.base import Algorithm, calibrated_threshold
from sdagger_cli.algorithms.dagger import DaggerPlan
from sdagger_cli.algorithms.selective import SelectivePlan, choose_classes
from sdagger_cli.algorithms.types import Decision, Plan, StepView, ThresholdPlan
from sdagger_cli.config.load import load_config, parse_params
from sdagger_cli.config.world import LabelsConfig
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES, SAFE, UNSAFE_CLASS_NAMES, scaled_l2
from sdagger_cli.learning.policy import EnsemblePolicy, PolicyOutput
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env

ALGOS = ["selective", "safedagger", "random", "oracle", "ensembledagger", "dagger", "bc",
         "hgdagger", "lazydagger", "thriftydagger", "bc_x5", "dagger_x5"]
"""The registry's order: the paper's five with SafeDAgger's two reference gates after it, the
three beyond the paper, then the two ensemble controls."""
LL, HL, LR, HR, LS, HS = (CLASS_NAMES.index(n) for n in UNSAFE_CLASS_NAMES)


# ------------------------------------------------------------------------------ helpers



def params_of(cls, raw):
    """An algorithm's typed parameters, as the runner parses them."""
    return parse_params(cls.Params, raw, cls.name)

def probs(cls: int, p: float = 0.9) -> np.ndarray:
    """A 7-way distribution whose argmax is ``cls`` with probability ``p``."""
    out = np.full(len(CLASS_NAMES), (1.0 - p) / (len(CLASS_NAMES) - 1))
    out[cls] = p
    return out


def output(class_probs=None, steering=0.0, speed=10.0, doubt=None) -> PolicyOutput:
    class_probs = probs(SAFE) if class_probs is None else np.asarray(class_probs, float)
    return PolicyOutput(steering=np.array([steering]), speed=np.array([speed]),
                        class_probs=class_probs[None],
                        doubt=None if doubt is None else np.array([doubt]))


class CountingExpert:
    """The expert function a StepView calls; counts its calls."""

    def __init__(self, action=(0.0, 10.0)):
        self.action = action
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return self.action


def view(class_probs=None, doubt=None, expert=None, steering=0.0, speed=10.0,
         seed=0) -> StepView:
    expert = expert or CountingExpert()
    return StepView(output(class_probs, steering, speed, doubt), expert,
                    np.random.default_rng(seed))


_CONFIGS: dict = {}


def config_for(algo: str, *overrides: str):
    key = (algo, overrides)
    if key not in _CONFIGS:
        _CONFIGS[key] = load_config(["experiment=smoke", *overrides], algo=algo)
    return _CONFIGS[key]


def make(algo: str, params: dict | None = None, *overrides: str):
    cls = get_algorithm(algo)
    return cls(config_for(algo, *overrides), parse_params(cls.Params, params or {}, cls.name))


def per_class(weakness: dict[str, float], mean_l2: dict[str, float | None]) -> dict:
    """A validation report's per_class block; unspecified classes get 0 / None."""
    out = {"safe": {"weakness": 0.0, "mean_l2": 0.1, "count": 5}}
    for name in UNSAFE_CLASS_NAMES:
        out[name] = {"weakness": weakness.get(name, 0.0), "mean_l2": mean_l2.get(name),
                     "count": 0 if mean_l2.get(name) is None else 3}
    return out


# ------------------------------------------------------------------------------ selective


def test_choose_classes_picks_the_two_largest_weakness_coefficients():
    stats = per_class({"LL": 0.2, "HL": 1.5, "LR": 0.1, "HR": 0.9, "LS": 1.4, "HS": 0.0},
                      {"LL": 0.4, "HL": 2.0, "LR": 0.99, "HR": 1.0, "LS": 1.5, "HS": None})
    dominant, allowable = choose_classes(stats, 2, 1.0)
    assert dominant == ["HL", "LS"]
    # mean l2 < 1 strictly: 0.99 is allowable, 1.0 is not; an empty class (None) is not.
    assert allowable == ["LL", "LR"]


def test_choose_classes_ignores_the_safe_class_and_breaks_ties_by_class_order():
    stats = per_class({"HR": 0.7, "LR": 0.7, "HS": 0.7, "LL": 0.1}, {})
    stats["safe"]["weakness"] = 99.0  # never a candidate
    dominant, allowable = choose_classes(stats, 2, 1.0)
    assert dominant == ["LR", "HR"]
    assert allowable == []
    assert choose_classes(stats, 3, 1.0)[0] == ["LR", "HR", "HS"]
    assert choose_classes(stats, 1, 1.0)[0] == ["LR"]
    # all equal (e.g. every coefficient 0): the paper's class order
    assert choose_classes(per_class({}, {}), 2, 1.0)[0] == ["LL", "HL"]


def test_choose_classes_allowable_threshold_is_a_parameter():
    stats = per_class({}, {"LL": 0.4, "HL": 1.2, "LR": 1.9, "HR": None, "LS": 2.0, "HS": 0.0})
    assert choose_classes(stats, 2, 2.0)[1] == ["LL", "HL", "LR", "HS"]
    assert choose_classes(stats, 2, 0.3)[1] == ["HS"]


SELECTIVE_VALIDATION = {"per_class": per_class({"HL": 2.0, "HR": 1.0, "LL": 0.5, "LS": 0.2},
                                                {"LL": 0.5, "HL": 0.8, "LR": 3.0, "HR": 2.0,
                                                 "LS": 0.9, "HS": 1.7})}


@pytest.fixture(scope="module")
def selective():
    """Selective SafeDAgger at the paper's operating point, P(safe) >= 0.5, and its plan."""
    algo = make("selective", {"unsafe_threshold": 0.5})
    plan = algo.begin_iteration(1, SELECTIVE_VALIDATION, None)
    assert plan == SelectivePlan(dominant=(HL, HR), allowable=(LL, HL, LS), threshold=0.5)
    assert plan.log() == {"dominant": "HL;HR", "allowable": "LL;HL;LS", "threshold": 0.5}
    return algo, plan


def test_selective_dominant_class_hands_over_and_queries(selective):
    algo, plan = selective
    for cls in (HL, HR):  # HL is dominant *and* allowable: dominant wins
        expert = CountingExpert()
        decision = algo.decide(view(probs(cls), expert=expert), plan)
        assert decision == Decision(expert_drives=True, query=True, trigger_class=cls)
        assert expert.calls == 0  # deciding needs no expert call


def test_selective_safe_and_allowable_classes_let_the_policy_drive(selective):
    algo, plan = selective
    for cls in (SAFE, LL, LS):
        expert = CountingExpert()
        decision = algo.decide(view(probs(cls), expert=expert), plan)
        assert decision.expert_drives is False and decision.query is False
        assert decision.trigger_class == -1
        assert expert.calls == 0


def test_selective_other_unsafe_classes_hand_over_and_query(selective):
    algo, plan = selective
    for cls in (LR, HS):
        decision = algo.decide(view(probs(cls)), plan)
        assert decision == Decision(expert_drives=True, query=True, trigger_class=cls)


def test_selective_predicted_class_is_safe_first_then_the_likeliest_unsafe(selective):
    """The paper's sequential labels: safe iff P(safe) >= 0.5; otherwise the most probable
    unsafe class (ties by class order), even when P(safe) is the single largest entry."""
    algo, plan = selective
    cases = [
        ([0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0], SAFE),
        ([0.9, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0], SAFE),
        ([0.4, 0.0, 0.0, 0.3, 0.3, 0.0, 0.0], LR),  # tie LR/HR -> LR
        ([0.45, 0.05, 0.1, 0.1, 0.1, 0.1, 0.1], HL),
        ([0.3, 0.0, 0.35, 0.0, 0.0, 0.35, 0.0], HL),  # tie HL/LS -> HL
        ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], HS),
    ]
    for p, expected in cases:
        step = view(np.array(p))
        assert step.predicted_class == expected, p
        decision = algo.decide(step, plan)
        if expected in (SAFE, LL, LS):  # safe or allowable (not dominant)
            assert decision == Decision(expert_drives=False, query=False), p
        else:
            assert decision == Decision(expert_drives=True, query=True, trigger_class=expected)


def test_selective_recomputes_its_classes_each_iteration():
    algo = make("selective", {"dominant_classes": 1, "allowable_l2": 0.5,
                              "unsafe_threshold": 0.5})
    plan = algo.begin_iteration(1, {"per_class": per_class({"LS": 1.0}, {"HS": 0.4})}, None)
    assert algo.decide(view(probs(LS)), plan).trigger_class == LS
    assert algo.decide(view(probs(HS)), plan).query is False
    assert algo.decide(view(probs(LL)), plan).query is True
    plan = algo.begin_iteration(2, {"per_class": per_class({"LL": 1.0}, {"LS": 0.1})}, None)
    assert plan.log() == {"dominant": "LL", "allowable": "LS", "threshold": 0.5}
    assert algo.decide(view(probs(LS)), plan).query is False
    assert algo.decide(view(probs(HS)), plan).trigger_class == HS


def test_a_selective_plan_built_directly_decides_as_one_from_begin_iteration():
    """The plan is all decide reads: one constructed by hand decides the same."""
    algo = make("selective")
    plan = SelectivePlan(dominant=(HS,), allowable=(LL,), threshold=0.2)
    assert plan.queried(HS) and plan.queried(HR) and not plan.queried(LL)
    assert algo.decide(view(safe_probs(0.85)), plan).query is False  # P(unsafe) 0.15 <= 0.2
    assert algo.decide(view(probs(HS, 0.3)), plan).trigger_class == HS
    assert algo.decide(view(probs(LL, 0.3)), plan).query is False


# ------------------------------------------------------------------------------ safedagger


def fixed_safedagger(threshold: float = 0.5):
    """SafeDAgger with a fixed threshold (0.5: Zhang and Cho's P(safe) >= 0.5), and its plan."""
    algo = make("safedagger", {"unsafe_threshold": threshold})
    plan = algo.begin_iteration(1, {}, None)
    assert plan == ThresholdPlan(threshold) and plan.log() == {"threshold": threshold}
    return algo, plan


def safe_probs(p_safe: float) -> np.ndarray:
    rest = (1.0 - p_safe) / 6
    return np.array([p_safe] + [rest] * 6)


@pytest.mark.parametrize("p_safe, hands_over", [
    (0.49, True), (0.4999, True), (0.5, False), (0.5001, False), (0.51, False), (0.0, True),
    (1.0, False),
])
def test_safedagger_hands_over_exactly_when_p_unsafe_exceeds_threshold(p_safe, hands_over):
    algo, plan = fixed_safedagger()
    expert = CountingExpert()
    decision = algo.decide(view(safe_probs(p_safe), expert=expert), plan)
    assert decision.expert_drives is hands_over
    assert decision.query is hands_over
    assert expert.calls == 0


def test_safedagger_and_the_predicted_class_agree_on_safe():
    algo, plan = fixed_safedagger()
    for p_safe in (0.0, 0.3, 0.49, 0.4999, 0.5, 0.5001, 0.7, 1.0):
        step = view(safe_probs(p_safe))
        assert algo.decide(step, plan).query is (step.predicted_class != SAFE)


def test_safedagger_collapses_the_unsafe_classes():
    # No single unsafe class beats "safe", but together they do: SafeDAgger is binary.
    algo, plan = fixed_safedagger()
    p = np.array([0.4, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1])
    assert algo.decide(view(p), plan).expert_drives is True


def test_safedagger_threshold_is_a_parameter():
    algo, plan = fixed_safedagger(0.2)
    assert algo.decide(view(safe_probs(0.79)), plan).query is True
    assert algo.decide(view(safe_probs(0.81)), plan).query is False


def stub_learner(class_probs: np.ndarray) -> StubPolicy:
    n = len(class_probs)
    return StubPolicy(PolicyOutput(np.zeros(n), np.full(n, 10.0), np.asarray(class_probs)))


def test_calibrated_threshold_flags_the_query_rate_of_the_scores():
    scores = np.linspace(0.0, 1.0, 1001)
    for rate in (0.05, 0.1, 0.5):
        threshold = calibrated_threshold(scores, rate)
        assert np.mean(scores > threshold) == pytest.approx(rate, abs=1e-3)


def calibrated(algo: str, rate: float, params: dict | None = None):
    """``algo`` under the calibrated protocol, at ``loop.query_rate=rate``."""
    return make(algo, params, "loop.protocol=calibrated", f"loop.query_rate={rate}")


def test_the_paper_protocol_is_the_default_and_never_drives_alone_to_calibrate():
    """Default: the fixed rules (P(unsafe) > 0.5, chi = 0.05); the learner's own drive is never
    asked for, so an iteration costs no calibration steps."""
    assert config_for("safedagger").loop.protocol == "paper"

    def never():
        raise AssertionError("the paper protocol does not calibrate")

    for name, threshold in (("safedagger", 0.5), ("selective", 0.5), ("ensembledagger", 0.05)):
        algo = make(name)
        validation = SELECTIVE_VALIDATION if name == "selective" else {}
        assert algo.begin_iteration(1, validation, never).threshold == threshold


def test_paper_protocol_safedagger_must_and_must_not_query():
    """A state the classifier calls unsafe (P(unsafe) 0.51) must be queried; one it calls safe
    (P(unsafe) 0.49) must not, however rarely it says unsafe."""
    algo = make("safedagger")
    plan = algo.begin_iteration(1, {}, None)
    assert algo.decide(view(safe_probs(0.49)), plan) == Decision(expert_drives=True, query=True)
    assert algo.decide(view(safe_probs(0.51)), plan) == Decision(expert_drives=False,
                                                                 query=False)


def test_calibrated_protocol_queries_a_state_the_paper_rule_would_not():
    """Under calibrated, a learner whose P(unsafe) never reaches 0.5 still queries its least
    confident states; under the paper protocol the same state is not queried."""
    p_unsafe = np.linspace(0.001, 0.02, 100)
    learner = stub_learner(np.array([safe_probs(1.0 - p) for p in p_unsafe]))
    state = view(safe_probs(1.0 - 0.02))
    for algo, queried in ((make("safedagger"), False), (calibrated("safedagger", 0.2), True)):
        plan = algo.begin_iteration(1, {}, lambda: learner.predict(None))
        assert algo.decide(state, plan).query is queried


def test_safedagger_calibrates_its_threshold_on_the_learners_own_drive():
    """Calibrated: before each iteration, the threshold on P(unsafe) is set so that
    query_rate of the states the learner drives to alone would hand over, however confident
    the classifier is that they are safe."""
    p_unsafe = np.linspace(0.001, 0.02, 100)  # a classifier that never says unsafe at 0.5
    learner = stub_learner(np.array([safe_probs(1.0 - p) for p in p_unsafe]))
    algo = calibrated("safedagger", 0.2)
    plan = algo.begin_iteration(1, {}, lambda: learner.predict(None))
    assert plan.log()["threshold"] == pytest.approx(np.quantile(p_unsafe, 0.8), abs=1e-6)
    flagged = [algo.decide(view(safe_probs(1.0 - p)), plan).query for p in p_unsafe]
    assert np.mean(flagged) == pytest.approx(0.2, abs=0.011)
    assert flagged[-1] and not flagged[0]  # the least confident states are the ones queried


def test_selective_calibration_counts_only_states_it_would_query():
    """The threshold is calibrated on the states whose likeliest unsafe class is queried
    (dominant, or not allowable); states whose class would pass never count towards the rate."""
    algo = calibrated("selective", 0.25)
    rows = []
    for k in range(40):  # P(unsafe) rising; classes cycle LL (allowable), HL, HR (dominant), LR
        p_unsafe = 0.01 + 0.001 * k
        row = np.full(7, 0.0)
        row[SAFE] = 1.0 - p_unsafe
        row[[LL, HL, HR, LR][k % 4]] = p_unsafe
        rows.append(row)
    rows = np.array(rows)
    own_drive = stub_learner(rows).predict
    plan = algo.begin_iteration(1, SELECTIVE_VALIDATION, lambda: own_drive(None))
    decisions = [algo.decide(view(row), plan) for row in rows]
    queried = [d.query for d in decisions]
    assert np.mean(queried) == pytest.approx(0.25, abs=0.03)
    assert not any(q for q, row in zip(queried, rows, strict=True) if row[LL] > 0)  # allowable
    assert 0.0 < plan.threshold < 0.05
    assert {d.trigger_class for d in decisions if d.query} <= {HL, HR, LR}


def test_selective_calibration_floors_at_zero_when_few_states_can_be_queried():
    algo = calibrated("selective", 0.5)
    rows = np.array([probs(LL, 0.3)] * 9 + [probs(HR, 0.3)])  # only 10% queryable
    own_drive = stub_learner(rows).predict
    plan = algo.begin_iteration(1, SELECTIVE_VALIDATION, lambda: own_drive(None))
    assert plan.threshold == 0.0
    nearly_safe = np.zeros(7)
    nearly_safe[[SAFE, HR]] = 0.99, 0.01
    assert algo.decide(view(nearly_safe), plan).query is True  # every queryable one is queried
    nearly_safe[[HR, LL]] = 0.0, 0.01
    assert algo.decide(view(nearly_safe), plan).query is False


# ------------------------------------------------------------------------------ ensembledagger


class StubPolicy:
    def __init__(self, out: PolicyOutput):
        self.out = out
        self.device = "cpu"
        self.calls = 0

    def act(self, frames, speeds):
        self.calls += 1
        return self.out

    def predict(self, samples, batch_size=256):
        return self.out


def ensemble(params: dict | None = None):
    """An EnsembleDAgger with a doubt threshold of 0.25, the doubt rule alone and only the
    hand-over states labelled, unless ``params`` say otherwise; and its plan."""
    algo = make("ensembledagger", {"doubt_threshold": 0.25, "discrepancy": False,
                                   "query_states": "handover", **(params or {})})
    plan = algo.begin_iteration(1, {}, None)
    assert plan.log() == {"threshold": algo.params.doubt_threshold}
    return algo, plan


@pytest.mark.parametrize("doubt, hands_over", [
    (0.0, False), (0.2499, False), (0.25, False), (0.2501, True), (3.0, True), (None, False),
])
def test_ensembledagger_doubt_threshold(doubt, hands_over):
    algo, plan = ensemble()
    expert = CountingExpert()
    step = view(doubt=doubt, expert=expert)
    decision = algo.decide(step, plan)
    assert decision.expert_drives is hands_over and decision.query is hands_over
    assert expert.calls == 0 and not step.expert_consulted  # no discrepancy check


def test_ensembledagger_paper_rule_labels_every_visited_state():
    """Menda et al.'s Algorithm 1: the novice acts while doubt <= chi and discrepancy <= tau,
    and every visited state is labelled (the expert is consulted at every step)."""
    algo = make("ensembledagger")
    assert (algo.params.doubt_threshold, algo.params.discrepancy_l2) == (0.05, 0.5)
    plan = algo.begin_iteration(1, {}, None)
    close = CountingExpert((math.radians(0.2), 10.0))  # scaled l2 0.4 <= tau
    assert algo.decide(view(doubt=0.05, expert=close), plan) == Decision(False, True)
    assert algo.decide(view(doubt=0.0501, expert=close), plan) == Decision(True, True)
    near = CountingExpert((0.0, 10.6))  # 0.6 m/s of speed error: scaled l2 0.3 <= tau
    assert algo.decide(view(doubt=0.0, expert=near), plan).expert_drives is False
    farther = CountingExpert((0.0, 11.01))  # scaled l2 0.505 > tau: the expert drives
    assert algo.decide(view(doubt=0.0, expert=farther), plan) == Decision(True, True)


def test_ensembledagger_threshold_from_the_validation_doubt_quantile():
    """Calibrated: the threshold is the 1 - query_rate quantile of the ensemble's doubt over
    its own drive, recomputed before each iteration; only hand-overs are queried."""
    labels = LabelsConfig()
    speeds = np.array([10.0, 10.0, 10.0, 10.0, 10.0])
    spread = np.array([0.0, 0.2, 0.4, 1.0, 2.0])  # speed std in m/s -> doubt = (0.5 std)^2 / 2
    members = [
        StubPolicy(PolicyOutput(np.zeros(5), speeds + sign * spread, np.tile(probs(SAFE), (5, 1))))
        for sign in (-1.0, 1.0)
    ]
    learner = EnsemblePolicy(members, labels)
    doubt = (0.5 * spread) ** 2 / 2
    np.testing.assert_allclose(learner.predict(None).doubt, doubt)
    algo = calibrated("ensembledagger", 0.5)
    plan = algo.begin_iteration(1, {}, lambda: learner.predict(None))
    assert plan.log() == {"threshold": pytest.approx(0.02)}  # the median of the doubt
    assert algo.decide(view(doubt=0.021), plan) == Decision(expert_drives=True, query=True)
    assert algo.decide(view(doubt=0.02), plan) == Decision(expert_drives=False, query=False)
    high = calibrated("ensembledagger", 0.25)
    plan = high.begin_iteration(1, {}, lambda: learner.predict(None))
    assert plan.threshold == pytest.approx(np.quantile(doubt, 0.75))
    assert high.decide(view(doubt=0.1), plan).query is False
    assert high.decide(view(doubt=0.16), plan).query is True


def test_ensembledagger_discrepancy_consults_the_expert_only_when_enabled():
    algo, plan = ensemble({"discrepancy": True, "discrepancy_l2": 0.5})
    labels = algo.config.labels
    # 0.2 deg of steering error: scaled l2 0.4 <= 0.5 -> policy keeps driving
    close = CountingExpert((math.radians(0.2), 10.0))
    step = view(doubt=0.0, expert=close)
    assert scaled_l2([0.0, 10.0], close.action, labels) == pytest.approx(0.4)
    assert algo.decide(step, plan) == Decision(expert_drives=False, query=False)
    assert step.expert_consulted and close.calls == 1
    # 2 m/s of speed error: scaled l2 1.0 > 0.5 -> expert takes over and labels
    far = CountingExpert((0.0, 12.0))
    step = view(doubt=0.0, expert=far)
    assert algo.decide(step, plan) == Decision(expert_drives=True, query=True)
    assert step.expert_consulted and far.calls == 1
    # doubt above threshold hands over without asking the expert to decide
    quiet = CountingExpert((0.0, 10.0))
    step = view(doubt=1.0, expert=quiet)
    assert algo.decide(step, plan).query is True
    assert not step.expert_consulted and quiet.calls == 0
    # disabled: never consulted, however far the expert is
    off, plan = ensemble({"discrepancy": False})
    step = view(doubt=0.0, expert=far)
    assert off.decide(step, plan).query is False and not step.expert_consulted


def test_stepview_calls_the_expert_once_per_step():
    expert = CountingExpert((0.1, 5.0))
    step = view(expert=expert)
    assert not step.expert_consulted
    np.testing.assert_allclose(step.expert_action(), [0.1, 5.0])
    step.expert_action()
    assert expert.calls == 1 and step.expert_consulted


def test_ensemble_combine_doubt_is_the_mean_scaled_variance():
    labels = LabelsConfig()  # 0.25 deg and 1 m/s each have norm tau_safe = 0.5
    a = PolicyOutput(np.array([0.0, 0.0]), np.array([10.0, 5.0]),
                     np.array([probs(SAFE, 1.0), probs(LL, 1.0)]))
    b = PolicyOutput(np.array([math.radians(0.2), 0.0]), np.array([12.0, 5.0]),
                     np.array([probs(LL, 1.0), probs(LL, 1.0)]))
    ensemble = EnsemblePolicy([StubPolicy(a), StubPolicy(b)], labels)
    out = ensemble.act(None, None)
    assert isinstance(out, PolicyOutput) and out.doubt is not None
    # sample 0: std steering 0.1 deg -> 0.2 scaled; std speed 1 m/s -> 0.5 scaled
    np.testing.assert_allclose(out.doubt, [(0.2**2 + 0.5**2) / 2, 0.0], atol=1e-12)
    np.testing.assert_allclose(out.steering, [math.radians(0.1), 0.0])
    np.testing.assert_allclose(out.speed, [11.0, 5.0])
    np.testing.assert_allclose(out.class_probs[0], (probs(SAFE, 1.0) + probs(LL, 1.0)) / 2)
    np.testing.assert_allclose(out.class_probs[1], probs(LL, 1.0))
    # three members, population std: steering deg (0, 0.3, 0.6) -> std sqrt(0.06)
    members = [PolicyOutput(np.array([math.radians(d)]), np.array([8.0]), probs(SAFE)[None])
               for d in (0.0, 0.3, 0.6)]
    doubt = EnsemblePolicy([StubPolicy(m) for m in members], labels)._combine(members).doubt
    np.testing.assert_allclose(doubt, [(2.0 * math.sqrt(0.06)) ** 2 / 2])
    assert ensemble.predict(None).doubt.shape == (2,)


# ------------------------------------------------------------------------------ dagger


def test_dagger_linear_beta_schedule():
    algo = make("dagger", {}, "loop.iterations=10")
    assert algo.params.beta_schedule == "linear"
    assert [algo.beta(i) for i in range(11)] == pytest.approx([1 - i / 10 for i in range(11)])
    assert algo.beta(12) == 0.0  # floored at 0
    assert algo.begin_iteration(3, {}, None).log() == {"beta": 0.7}


def test_dagger_exponential_beta_schedule():
    algo = make("dagger", {"beta_schedule": "exponential", "beta_decay": 0.6})
    assert [algo.beta(i) for i in range(6)] == pytest.approx([0.6**i for i in range(6)])
    assert algo.begin_iteration(2, {}, None).log() == {"beta": 0.36}


def test_dagger_beta_one_expert_always_drives_beta_zero_never():
    algo = make("dagger", {}, "loop.iterations=4")
    plan = algo.begin_iteration(0, {}, None)
    assert plan == DaggerPlan(beta=1.0)
    rng = np.random.default_rng(1)
    expert = CountingExpert()
    decisions = [algo.decide(StepView(output(), expert, rng), plan) for _ in range(500)]
    assert all(d.expert_drives and d.query for d in decisions)
    plan = algo.begin_iteration(4, {}, None)  # beta 0
    decisions = [algo.decide(StepView(output(), expert, rng), plan) for _ in range(500)]
    assert not any(d.expert_drives for d in decisions)
    assert all(d.query for d in decisions)  # every visited state is labelled
    assert expert.calls == 0


def test_dagger_mixture_fraction_follows_beta():
    algo = make("dagger", {}, "loop.iterations=4")
    plan = algo.begin_iteration(1, {}, None)  # beta 0.75
    rng = np.random.default_rng(2)
    drives = [algo.decide(StepView(output(), CountingExpert(), rng), plan).expert_drives
              for _ in range(4000)]
    assert np.mean(drives) == pytest.approx(0.75, abs=0.03)


# ------------------------------------------------------------------------------ registry


def test_registry_lists_the_algorithms_and_controls_in_rank_order_with_titles():
    assert available() == ALGOS
    for name in ALGOS:
        cls = get_algorithm(name)
        assert issubclass(cls, Algorithm) and cls.name == name
    assert list(titles().values()) == [
        "Selective SafeDAgger", "SafeDAgger", "Random gate", "Oracle gate (not deployable)",
        "EnsembleDAgger", "DAgger", "BC", "HG-DAgger", "LazyDAgger", "ThriftyDAgger", "BC ×5",
        "DAgger ×5"]
    assert control_algorithms() == {"random": "safedagger", "oracle": "safedagger",
                                    "bc_x5": "bc", "dagger_x5": "dagger"}


def test_unknown_algorithm_names_the_available_ones():
    with pytest.raises(UserInputError, match="unknown algorithm 'nope'") as error:
        get_algorithm("nope")
    for name in ALGOS:
        assert name in str(error.value)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("algo, raw, message", [
    ("selective", {"bogus": 1}, "bogus"),
    ("selective", {"dominant_classes": 0}, "dominant_classes"),
    ("selective", {"dominant_classes": 7}, "dominant_classes"),
    ("selective", {"dominant_classes": "two"}, "two"),
    ("selective", {"allowable_l2": -1.0}, "allowable_l2"),
    ("safedagger", {"unsafe_threshold": 1.5}, "unsafe_threshold"),
    ("safedagger", {"unsafe_threshold": 0.0}, "unsafe_threshold"),
    ("ensembledagger", {"members": 1}, "members"),
    ("ensembledagger", {"doubt_threshold": 0.0}, "doubt_threshold"),
    ("ensembledagger", {"query_states": "some"}, "query_states"),
    ("safedagger", {"query_rate": 0.1}, "query_rate"),
    ("selective", {"unsafe_threshold": 1.0}, "unsafe_threshold"),
    ("ensembledagger", {"discrepancy_l2": -0.5}, "discrepancy_l2"),
    ("ensembledagger", {"discrepancy": "maybe"}, "maybe"),
    ("dagger", {"beta_schedule": "cubic"}, "beta_schedule"),
    ("dagger", {"beta_decay": 1.0}, "beta_decay"),
    ("dagger", {"beta_decay": "fast"}, "fast"),
    ("bc", {"anything": 1}, "anything"),
    ("hgdagger", {"takeover_margin_m": -1.0}, "takeover_margin_m"),
    ("hgdagger", {"handback_margin_m": 1.0}, "handback_margin_m"),
    ("hgdagger", {"takeover_horizon_s": 0.0}, "takeover_horizon_s"),
    ("lazydagger", {"tau_auto": 0.0}, "tau_auto"),
    ("lazydagger", {"noise_std": -0.1}, "noise_std"),
    ("lazydagger", {"noise": "loud"}, "loud"),
    ("lazydagger", {"classifier_data": "everything"}, "classifier_data"),
    ("thriftydagger", {"target_rate": 0.0}, "target_rate"),
    ("thriftydagger", {"members": 1}, "members"),
    ("thriftydagger", {"risk_horizon": 0}, "risk_horizon"),
    ("thriftydagger", {"risk_positive_share": 1.0}, "risk_positive_share"),
    ("thriftydagger", {"risk_target": "oracle"}, "risk_target"),
    ("thriftydagger", {"gamma": 0.0}, "gamma"),
    ("thriftydagger", {"episode_steps": 0}, "episode_steps"),
    ("dagger", {"members": 0}, "members"),
    ("bc", {"members": 65}, "members"),
    ("bc", {"bootstrap": "yes"}, "yes"),
    ("bc_x5", {"members": 1}, "members"),
    ("dagger_x5", {"members": 1}, "members"),
    ("safedagger", {"members": 2, "detector": "own_drive"}, "members=1"),
    ("lazydagger", {"bootstrap": True}, "classifier_data=held_out"),
])
def test_parse_params_rejects_unknown_keys_and_bad_values(algo, raw, message):
    with pytest.raises(UserInputError, match=message) as error:
        params_of(get_algorithm(algo), raw)
    assert "\n" not in str(error.value)


def test_parse_params_reads_the_shipped_defaults():
    for name in ALGOS:  # under a preset without algo_presets (paper sets DAgger's beta)
        cls = get_algorithm(name)
        params = params_of(cls, load_config(["experiment=default"], algo=name).algo)
        assert params == params_of(cls, {})  # conf/algo/<name>.yaml = the dataclass defaults
    params = params_of(get_algorithm("ensembledagger"), {"members": 3, "discrepancy": True})
    assert params.members == 3 and params.discrepancy is True


def test_register_makes_a_new_algorithm_available():
    @register("test_always_expert")
    class AlwaysExpert(Algorithm):
        def decide(self, step, plan):
            return Decision(expert_drives=True, query=True)

    try:
        assert get_algorithm("test_always_expert") is AlwaysExpert
        assert "test_always_expert" in available()
        assert AlwaysExpert.name == "test_always_expert"
        register("test_always_expert")(AlwaysExpert)  # re-registering the same class is fine
        with pytest.raises(ValueError, match="registered twice"):
            @register("test_always_expert")
            class Impostor(Algorithm):
                pass
    finally:
        algorithms._REGISTRY.pop("test_always_expert", None)
    assert available() == ALGOS


def test_adding_an_algorithm_is_one_file(tmp_path, monkeypatch):
    """A module dropped into the package's search path is discovered on the next lookup."""
    (tmp_path / "test_plugin_algo.py").write_text(textwrap.dedent("""
        from sdagger_cli.algorithms import register
        from sdagger_cli.algorithms.base import Algorithm
        from sdagger_cli.algorithms.types import Decision

        @register("plugin")
        class Plugin(Algorithm):
            def decide(self, step, plan):
                return Decision(expert_drives=False, query=False)
    """))
    monkeypatch.setattr(algorithms, "__path__", [*algorithms.__path__, str(tmp_path)])
    monkeypatch.setattr(algorithms, "_DISCOVERED", False)
    try:
        assert "plugin" in available()
        cls = get_algorithm("plugin")
        algo = cls(load_config(["experiment=smoke"], algo="plugin"), params_of(cls, {}))
        plan = algo.begin_iteration(1, {}, None)
        assert plan == Plan() and plan.log() == {}
        assert algo.decide(view(), plan) == Decision(expert_drives=False, query=False)
    finally:
        algorithms._REGISTRY.pop("plugin", None)
        sys.modules.pop("sdagger_cli.algorithms.test_plugin_algo", None)


# ------------------------------------------------------------------------------ collect


def single_car_config():
    """The smoke config with one rollout car: the step-by-step rules below follow one car."""
    return config_for("selective", "loop.rollout_cars=1")

@pytest.fixture(scope="module")
def env():
    return make_env("train", single_car_config())


class ExpertLikeLearner:
    """A learner that drives like the expert (so the car stays on the road and every state is
    'safe') and predicts a chosen class; or, with ``offset``, is off by a fixed steering."""

    def __init__(self, env, cls: int = SAFE, offset: float = 0.0):
        self.env = env
        self.expert = Expert(env.track, single_car_config().expert)
        self.cls = cls
        self.offset = offset
        self.device = "cpu"
        self.calls = 0

    def act(self, frames, speeds):
        assert frames.shape[0] == 1 and speeds.shape[0] == 1
        self.calls += 1
        steering, speed = self.expert.act(self.env.state)
        return output(probs(self.cls), steering + self.offset, speed)


class Scripted(Algorithm):
    """Decides by a function of the step number (and the StepView)."""

    def __init__(self, config, rule):
        super().__init__(config, None)
        self.rule = rule
        self.n = 0

    def decide(self, step, plan):
        decision = self.rule(self.n, step)
        self.n += 1
        return decision


class CountedExpert(Expert):
    """The expert, counting every act call the collection loop makes."""

    def __init__(self, env):
        super().__init__(env.track, single_car_config().expert)
        self.calls = 0

    def act(self, state):
        self.calls += 1
        return super().act(state)


@pytest.fixture
def expert(env):
    return CountedExpert(env)


def collect(algo, env, learner, budget, max_steps, seed=0, expert=None, plan=None):
    """The rollout of ``algo`` under ``plan`` (default: the one it prepares, with no own drive
    and no validation)."""
    expert = expert or CountedExpert(env)
    if plan is None:
        plan = algo.begin_iteration(1, {}, None)
    return rollout.collect(algo, plan, env, learner, expert, budget,
                           np.random.default_rng(seed), max_steps)


@pytest.mark.parametrize("expert_drives", [True, False])
def test_collect_stops_at_exactly_the_budget(env, expert, expert_drives):
    config = single_car_config()
    algo = Scripted(config, lambda n, s: Decision(expert_drives=expert_drives, query=True))
    learner = ExpertLikeLearner(env)
    samples, stats = collect(algo, env, learner, budget=7, max_steps=1000, expert=expert)
    assert stats.queries == 7 and len(samples) == 7 and stats.steps == 7
    assert learner.calls == 7 and expert.calls == 7  # one call a step, driving or not
    assert stats.expert_calls == 0 and stats.handovers == 0
    assert sum(stats.queries_by_class) == 7 and sum(stats.true_classes) == 7
    assert stats.true_classes[SAFE] == 7  # the learner acts as the expert: all safe
    assert stats.query_unsafe_share == 0.0 and stats.steps_per_query == 1.0 and not stats.capped
    assert samples.images.shape == (7, config.camera.roi_height, config.camera.roi_width, 3)
    assert set(samples.camera.tolist()) == {0}  # loop.query_cameras: front only


def test_collect_with_a_real_algorithm_stops_at_exactly_the_budget(env):
    # SafeDAgger with a learner that always says unsafe: every state is a query.
    algo = make("safedagger", {"unsafe_threshold": 0.5}, "loop.rollout_cars=1")
    samples, stats = collect(algo, env, ExpertLikeLearner(env, cls=HR), budget=16,
                             max_steps=400)
    assert stats.queries == 16 == len(samples) == stats.steps
    # selective: a dominant predicted class is queried with its trigger class recorded
    algo = make("selective", {"unsafe_threshold": 0.5}, "loop.rollout_cars=1")
    plan = algo.begin_iteration(1, {"per_class": per_class({"LS": 1.0, "HS": 0.5}, {})}, None)
    samples, stats = collect(algo, env, ExpertLikeLearner(env, cls=LS), budget=5, max_steps=400,
                             plan=plan)
    assert stats.queries == 5 == len(samples)
    assert stats.queries_by_class == [0, 0, 0, 0, 0, 5, 0]
    assert stats.true_classes[SAFE] == 5


def test_collect_labels_queried_states_with_the_expert(env):
    offset = math.radians(3.0)  # far beyond tau_safe: every state is unsafe
    algo = Scripted(single_car_config(), lambda n, s: Decision(False, True))
    samples, stats = collect(algo, env, ExpertLikeLearner(env, offset=offset), 6, 1000)
    assert stats.true_classes[SAFE] == 0 and sum(stats.true_classes) == 6
    # no trigger class: queries are counted by the true class, in the unsafe classes
    assert stats.queries_by_class == stats.true_classes
    # the labels are the expert's, not the learner's (which is offset by 3 degrees)
    config = single_car_config()
    expert = Expert(env.track, config.expert)
    fresh = make_env("train", config)
    fresh.place_at_random(np.random.default_rng(0), config.env.start_speed)
    np.testing.assert_allclose(samples.actions[0], expert.act(fresh.state), atol=1e-5)
    assert abs(samples.actions[0, 0] - (expert.act(fresh.state)[0] + offset)) > 0.04


def test_collect_without_queries_stops_at_max_steps(env, expert):
    algo = Scripted(single_car_config(), lambda n, s: Decision(False, False))
    samples, stats = collect(algo, env, ExpertLikeLearner(env), budget=16, max_steps=25,
                             expert=expert)
    assert stats.queries == 0 and len(samples) == 0 and stats.steps == 25 and stats.capped
    assert stats.query_unsafe_share is None and stats.steps_per_query is None
    assert stats.expert_calls == 0 and stats.handovers == 0
    assert expert.calls == 0
    assert samples.images.shape[1:] == (59, 255, 3)


def test_collect_counts_expert_calls_only_when_not_queried(env, expert):
    def rule(n, step):
        if n % 3 == 0:
            step.expert_action()  # a decision-only call (a discrepancy check)
            return Decision(expert_drives=False, query=False)
        if n % 3 == 1:
            step.expert_action()  # consulted, then queried: a query, not an extra call
            return Decision(expert_drives=False, query=True)
        return Decision(expert_drives=False, query=False)

    algo = Scripted(single_car_config(), rule)
    samples, stats = collect(algo, env, ExpertLikeLearner(env), budget=100, max_steps=30,
                             expert=expert)
    assert stats.steps == 30 and stats.queries == 10 == len(samples)
    assert stats.expert_calls == 10
    assert expert.calls == 20  # one expert evaluation per consulted step


def test_collect_expert_driving_without_query_is_an_expert_call(env, expert):
    algo = Scripted(single_car_config(), lambda n, s: Decision(True, False))
    _, stats = collect(algo, env, ExpertLikeLearner(env), budget=10, max_steps=12,
                       expert=expert)
    assert stats.queries == 0 and stats.expert_calls == 12 == expert.calls
    assert stats.handovers == 0


def test_collect_counts_handovers_when_the_driver_changes(env, expert):
    # expert for 3 steps, policy for 3, expert for 3, policy for 3: 3 hand-overs
    pattern = [True] * 3 + [False] * 3 + [True] * 3 + [False] * 3
    algo = Scripted(single_car_config(),
                    lambda n, s: Decision(expert_drives=pattern[n], query=pattern[n]))
    samples, stats = collect(algo, env, ExpertLikeLearner(env), budget=100, max_steps=12,
                             expert=expert)
    assert stats.offroad_events == 0
    assert stats.steps == 12 and stats.queries == 6 == len(samples)
    assert stats.handovers == 3 and expert.calls == 6
    # alternating every step: 11 hand-overs in 12 steps
    algo = Scripted(single_car_config(), lambda n, s: Decision(n % 2 == 0, False))
    _, stats = collect(algo, env, ExpertLikeLearner(env), budget=100, max_steps=12)
    assert stats.handovers == 11


def test_collect_is_reproducible_for_a_seed(env):
    def run(seed):
        algo = Scripted(single_car_config(), lambda n, s: Decision(n % 4 == 0, True))
        return collect(algo, env, ExpertLikeLearner(env), 8, 100, seed=seed)

    (a, sa), (b, sb), (c, _) = run(3), run(3), run(4)
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert sa == sb
    assert not np.array_equal(a.s, c.s)


def test_bc_collects_exactly_the_budget_from_the_expert(env):
    algo = make("bc", {}, "loop.rollout_cars=1")

    class Shifted:
        """Predicts the expert's label plus a fixed steering offset."""

        def __init__(self, offset):
            self.offset = offset

        def predict(self, samples):
            return PolicyOutput(samples.actions[:, 0] + self.offset, samples.actions[:, 1],
                                np.tile(probs(SAFE), (len(samples), 1)))

    expert = CountedExpert(env)
    samples, stats = collect(algo, env, Shifted(math.radians(3.0)), 20, 400, expert=expert)
    assert len(samples) == 20 == stats.queries == sum(stats.queries_by_class)
    assert stats.queries_by_class == stats.true_classes  # the learner's class at each sample
    assert stats.true_classes[SAFE] == 0  # 3 degrees off: every state is unsafe
    _, stats = collect(algo, env, Shifted(0.0), 20, 400, expert=expert)
    assert stats.true_classes[SAFE] == 20  # a learner that acts as the expert: all safe
    assert stats.expert_calls == 0 and stats.handovers == 0
    with pytest.raises(AssertionError):
        algo.decide(view(), Plan())


class ConstantLearner:
    """Any number of cars; drives gently straight on and says safe. Counts batched calls."""

    device = "cpu"

    def __init__(self):
        self.batches: list[int] = []

    def act(self, frames, speeds):
        self.batches.append(len(frames))
        n = len(frames)
        return PolicyOutput(np.zeros(n), np.full(n, 8.0), np.tile(probs(SAFE), (n, 1)))


def test_collect_with_several_cars_batches_inference_and_stops_at_exactly_the_budget(env):
    """loop.rollout_cars cars in lockstep, one inference per step for all of them; the query
    that reaches the budget ends the iteration mid-step."""
    config = config_for("selective", "loop.rollout_cars=4")
    algo = Scripted(config, lambda n, s: Decision(expert_drives=False, query=True))
    learner = ConstantLearner()
    samples, stats = collect(algo, env, learner, budget=7, max_steps=1000)
    assert stats.queries == 7 == len(samples) == stats.steps
    assert learner.batches == [4, 4]
    # each car's hand-overs are its own: alternating cars never count as a hand-over
    algo = Scripted(config, lambda n, s: Decision(expert_drives=(n % 4) < 2, query=False))
    expert = CountedExpert(env)
    _, stats = collect(algo, env, ConstantLearner(), budget=10, max_steps=40, expert=expert)
    assert stats.steps == 40 and stats.handovers == 0 and expert.calls == 20
    # reproducible, and the cars start at different poses
    first = collect(Scripted(config, lambda n, s: Decision(False, True)), env,
                    ConstantLearner(), 8, 100, seed=5)[0]
    again = collect(Scripted(config, lambda n, s: Decision(False, True)), env,
                    ConstantLearner(), 8, 100, seed=5)[0]
    np.testing.assert_array_equal(first.images, again.images)
    assert len(set(np.round(first.s[:4], 3).tolist())) == 4


def test_drive_alone_returns_the_learners_outputs(env):
    config = config_for("selective", "loop.rollout_cars=4")
    learner = ConstantLearner()
    drive = rollout.drive_alone(env, learner, config, np.random.default_rng(0), 10)
    assert drive.class_probs.shape == (10, 7) and drive.doubt is None
    assert learner.batches == [4, 4, 2]


def test_dagger_indicator_beta_schedule_hands_the_car_to_the_learner_after_d0():
    """Ross et al. 2011's beta_i = I(i = 1): D0 is the expert's round, then the learner alone."""
    algo = make("dagger", {"beta_schedule": "indicator"}, "loop.iterations=10")
    assert [algo.beta(i) for i in range(11)] == [1.0] + [0.0] * 10
    plan = algo.begin_iteration(1, {}, None)
    assert plan.log() == {"beta": 0.0}
    rng = np.random.default_rng(1)
    decisions = [algo.decide(StepView(output(), CountingExpert(), rng), plan)
                 for _ in range(200)]
    assert not any(d.expert_drives for d in decisions) and all(d.query for d in decisions)
