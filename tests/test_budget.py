"""Budget-matched gates (algorithms.budget): every round spends exactly T within its horizon,
whatever the scores; a gate chooses only which states; the random and oracle gates are the
brackets; a budget-matched round through the one rollout loop on the real train track."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from sdagger_cli.algorithms import get_algorithm
from sdagger_cli.algorithms.budget import BudgetGate, pool_choice, quantile
from sdagger_cli.algorithms.rollout import collect
from sdagger_cli.algorithms.types import Plan
from sdagger_cli.config.load import load_config, parse_params
from sdagger_cli.config.schema import round_horizon
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES, SAFE, scaled_l2
from sdagger_cli.learning.policy import PolicyOutput
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import make_env


def offer_all(gate: BudgetGate, scores) -> list[bool]:
    return [gate.offer(score) for score in scores]


@pytest.mark.parametrize("scores", [
    np.random.default_rng(0).random(400),          # any scores
    np.zeros(400),                                 # a gate that never ranks one state higher
    np.linspace(1.0, 0.0, 400),                    # the best states first
    np.linspace(0.0, 1.0, 400),                    # the best states last
])
def test_a_round_spends_exactly_its_budget_within_the_horizon(scores):
    budget, horizon = 40, 400
    gate = BudgetGate(budget, horizon)
    queries = offer_all(gate, scores)
    assert sum(queries) == budget
    # what a fill queried is the round's tail, where no more steps remained than labels
    steps_left = horizon - np.arange(horizon)
    labels_left = budget - np.concatenate([[0], np.cumsum(queries)[:-1]])
    forced = (steps_left <= labels_left) & (labels_left > 0)
    assert gate.filled == int(forced.sum())
    assert all(queries[i] for i in np.flatnonzero(forced))


def test_equal_scores_are_all_filled_and_rising_scores_are_chosen_by_rank():
    flat = BudgetGate(10, 100)
    assert sum(offer_all(flat, np.zeros(100))) == 10 and flat.filled == 10
    rising = BudgetGate(10, 100)
    queries = offer_all(rising, np.arange(100.0))
    # every new score is the highest so far, so each beats the running quantile until spent
    assert queries[1:11] == [True] * 10 and rising.filled == 0


def test_a_spent_gate_queries_nothing_more():
    gate = BudgetGate(3, 100)
    queries = offer_all(gate, np.arange(100.0))
    assert sum(queries) == 3 and not any(queries[4:])


def test_the_running_quantile_is_numpys():
    values = sorted(np.random.default_rng(1).random(37).tolist())
    for q in (0.0, 0.1, 0.5, 0.93, 1.0):
        assert quantile(values, q) == pytest.approx(float(np.quantile(values, q)), abs=1e-12)


def test_the_pool_takes_the_highest_scores_earlier_first_among_equals():
    scores = [0.1, 0.9, 0.5, 0.9, 0.2, 0.5]
    assert pool_choice(scores, 3) == [1, 2, 3]
    assert pool_choice(scores, 10) == list(range(6))


@pytest.mark.parametrize("budget, rate, horizon", [(320, 0.1, 3200), (16, 0.1, 160),
                                                   (7, 0.3, 24), (5, 0.99, 6)])
def test_the_horizon_is_the_budget_over_the_rate(budget, rate, horizon):
    assert round_horizon(budget, rate) == horizon == max(budget, math.ceil(budget / rate - 1e-9))


def test_a_horizon_beyond_the_step_cap_is_refused_in_one_line():
    with pytest.raises(UserInputError, match="loop.max_rollout_steps"):
        load_config(["experiment=smoke", "loop.protocol=budget", "loop.query_rate=0.01"])
    with pytest.raises(UserInputError, match="loop.query_cameras"):
        load_config(["experiment=smoke", "loop.protocol=budget_pool",
                     "loop.query_cameras=[front,left]"])


def make(algo: str, *overrides: str):
    cls = get_algorithm(algo)
    config = load_config(["experiment=smoke", "loop.rollout_cars=1", *overrides], algo=algo)
    return cls(config, parse_params(cls.Params, {}, cls.name))


def probs(p_safe: float) -> np.ndarray:
    out = np.full(len(CLASS_NAMES), (1.0 - p_safe) / (len(CLASS_NAMES) - 1))
    out[SAFE] = p_safe
    return out


@pytest.fixture(scope="module")
def env():
    return make_env("train", load_config(["experiment=smoke", "loop.rollout_cars=1"]))


class WobblingLearner:
    """Steers off the expert by a sine of its step count (so its true error varies from state
    to state), says P(safe) 0.9 everywhere (a class head that ranks nothing) and doubts by
    another sine (an ensemble's doubt that varies)."""

    device = "cpu"

    def __init__(self, env):
        self.env, self.n = env, 0
        self.expert = Expert(env.track, load_config(["experiment=smoke"]).expert)

    def act(self, frames, speeds):
        steering, speed = self.expert.act(self.env.state)
        self.n += 1
        return PolicyOutput(np.array([steering + math.radians(3 * math.sin(self.n / 5))]),
                            np.array([speed]), probs(0.9)[None],
                            np.array([0.05 * (1 + math.sin(self.n / 7))]))


def risk_of_steering(frames, speeds, actions):
    """A stand-in Q_risk: lower the further the learner steers from straight."""
    return 1.0 / (1.0 + 50.0 * np.abs(actions[:, 0]))


def budget_plan(algorithm, algo: str) -> Plan:
    """The plan a budget-matched round of ``algo`` runs under, without a trained learner:
    Selective's weak classes everywhere, ThriftyDAgger's solo drive as a spread of doubts and
    Q_risk values (and the stand-in Q_risk)."""
    if algo == "selective":
        return algorithm.begin_iteration(1, {"per_class": {
            name: {"weakness": 0.0, "mean_l2": 2.0} for name in CLASS_NAMES}}, None)
    if algo == "lazydagger":
        return algorithm.begin_iteration(1, {}, None)
    if algo == "thriftydagger":
        from sdagger_cli.algorithms.thriftydagger import ThriftyPlan
        return ThriftyPlan(0.09, 0.3, 0.6, 0.05, risk_of_steering, 0,
                           np.linspace(0.0, 0.1, 100), np.linspace(0.2, 1.0, 100))
    return Plan()


GATES = ["safedagger", "selective", "random", "oracle", "hgdagger", "lazydagger",
         "thriftydagger"]


@pytest.mark.parametrize("protocol", ["budget", "budget_pool"])
@pytest.mark.parametrize("algo", GATES)
def test_every_gate_spends_t_within_the_horizon_through_the_rollout(env, algo, protocol):
    algorithm = make(algo, f"loop.protocol={protocol}")
    assert algorithm.budget_matched
    plan = budget_plan(algorithm, algo)
    budget, horizon = 12, round_horizon(12, algorithm.config.loop.query_rate)
    samples, stats = collect(algorithm, plan, env, WobblingLearner(env),
                             Expert(env.track, algorithm.config.expert), budget,
                             np.random.default_rng(0), 10_000)
    assert stats.queries == budget == len(samples) and not stats.capped
    assert stats.steps <= horizon
    if protocol == "budget_pool":
        assert stats.steps == horizon and stats.handovers == 0
        assert stats.columns["budget_filled"] == 0
    # the oracle asks the expert at every state, HG-DAgger watches every state the learner
    # drives; every ask that labels nothing is counted
    expected_calls = stats.steps - stats.queries if algo in ("oracle", "hgdagger") else 0
    assert stats.expert_calls == expected_calls


def test_the_pool_oracle_labels_the_states_of_highest_true_error(env):
    """Under budget_pool the oracle's labels are the T states of the highest true l2 of the
    drive, and its logged threshold is the lowest of them."""
    algorithm = make("oracle", "loop.protocol=budget_pool")
    seen = []
    score = algorithm.gate_score

    def recording(step, plan):
        seen.append(score(step, plan))
        return seen[-1]

    algorithm.gate_score = recording
    learner = WobblingLearner(env)
    samples, stats = collect(algorithm, Plan(), env, learner,
                             Expert(env.track, algorithm.config.expert), 12,
                             np.random.default_rng(0), 10_000)
    assert stats.columns["budget_threshold"] == sorted(seen)[-12]
    assert len(samples) == 12 and (samples.camera == 0).all()
    assert stats.true_classes[SAFE] == sum(score <= algorithm.config.labels.tau_safe
                                           for score in sorted(seen)[-12:])


def test_the_random_gate_queries_at_the_query_rate_under_the_papers_protocol(env):
    algorithm = make("random")
    _, stats = collect(algorithm, Plan(), env, WobblingLearner(env),
                       Expert(env.track, algorithm.config.expert), 10**6,
                       np.random.default_rng(0), 2000)
    rate = algorithm.config.loop.query_rate
    assert stats.queries == pytest.approx(rate * 2000, abs=4 * math.sqrt(2000 * rate))


def test_the_oracle_under_the_papers_protocol_queries_the_truly_unsafe_states():
    algorithm = make("oracle")
    out = PolicyOutput(np.array([0.0]), np.array([10.0]), probs(0.9)[None], None)
    from sdagger_cli.algorithms.types import StepView
    tau = algorithm.config.labels.tau_safe
    for offset_deg in (0.0, 0.1, 0.3, 1.0):
        expert_action = np.array([math.radians(offset_deg), 10.0])
        view = StepView(out, lambda a=expert_action: a, np.random.default_rng(0))
        unsafe = float(scaled_l2(view.action, expert_action, algorithm.config.labels)) > tau
        decision = algorithm.decide(view, Plan())
        assert decision.query == decision.expert_drives == unsafe


@pytest.mark.parametrize("protocol", ["budget", "budget_pool"])
def test_dagger_has_no_gate_and_collects_the_same_round_under_a_budget_protocol(env, protocol):
    """DAgger (no gate score) runs its own rule under a budget protocol: the same samples and
    stats as under the paper's, which is why runs.grid.unread_keys lets its finished runs
    stand beside budget-matched gates."""
    from dataclasses import asdict, fields

    def round_under(setting: str):
        algorithm = make("dagger", f"loop.protocol={setting}")
        assert not algorithm.budget_matched and not algorithm.has_gate_score()
        return collect(algorithm, algorithm.begin_iteration(1, {}), env, WobblingLearner(env),
                       Expert(env.track, algorithm.config.expert), 12,
                       np.random.default_rng(0), 10_000)

    (paper_samples, paper_stats), (samples, stats) = round_under("paper"), round_under(protocol)
    assert asdict(stats) == asdict(paper_stats) and stats.queries == 12
    for f in fields(samples):
        np.testing.assert_array_equal(getattr(samples, f.name), getattr(paper_samples, f.name))


@pytest.mark.parametrize("length", [1, 4, 10])
def test_interventions_spend_exactly_t_their_states_unscored_and_spread_over_the_horizon(
        length):
    """Each started intervention labels ``length`` states in all (its forced ones through
    take()): the round still spends exactly T within the horizon, no forced state is scored,
    and the rate allows for the labels an intervention costs, so T is not spent early."""
    budget, horizon = 320, 3200  # the paper preset's round
    gate, scores = BudgetGate(budget, horizon), np.random.default_rng(2).random(horizon)
    labels, offers, step, last = 0, 0, 0, 0
    while step < horizon:
        offers += 1
        started = gate.offer(scores[step])
        labels += started
        step += 1
        for _ in range(length - 1 if started else 0):
            if step == horizon:
                break
            labels += gate.take()
            step += 1
        if labels and not last and labels == budget:
            last = step
    assert labels == budget and gate.remaining_budget == 0
    assert len(gate.seen) == offers and all(math.isfinite(x) for x in gate.seen)
    assert gate.forced == budget - gate.started
    assert last >= 0.9 * horizon  # spent over the round, not in its first part


def watched(algorithm):
    """Wrap ``algorithm``'s gate_score and budget_decision to record what each step saw."""
    scores, decisions = [], []
    score, decide = algorithm.gate_score, algorithm.budget_decision

    def scoring(step, plan):
        assert not step.expert_in_control  # an intervention's states are never scored
        scores.append(score(step, plan))
        return scores[-1]

    def deciding(step, plan, query):
        decisions.append((step.expert_in_control, query, decide(step, plan, query)))
        return decisions[-1][2]

    algorithm.gate_score, algorithm.budget_decision = scoring, deciding
    return scores, decisions


@pytest.mark.parametrize("algo", ["hgdagger", "lazydagger", "thriftydagger"])
def test_an_intervention_is_labelled_until_the_expert_hands_back(env, algo):
    """HG-, Lazy- and ThriftyDAgger keep their reference's intervention under budget matching:
    once the expert takes the car it drives on, every state labelled and counted against T,
    until its hand-back rule gives the car back (LazyDAgger's hysteresis, kept); the learner's
    own states are scored, finitely."""
    algorithm = make(algo, "loop.protocol=budget")
    assert algorithm.budget_interventions
    scores, decisions = watched(algorithm)
    _, stats = collect(algorithm, budget_plan(algorithm, algo), env, WobblingLearner(env),
                       Expert(env.track, algorithm.config.expert), 40,
                       np.random.default_rng(0), 10_000)
    assert stats.queries == 40 and all(math.isfinite(x) for x in scores)
    assert len(scores) + sum(in_control for in_control, _, _ in decisions) == stats.steps
    for (_, _, before), (in_control, query, decision) in itertools.pairwise(decisions):
        kept = before.expert_drives and not before.hand_back
        assert in_control == kept  # one car that never left the road here
        if in_control:
            assert query and decision.query and decision.expert_drives
    assert any(in_control for in_control, _, _ in decisions)  # some intervention went on
    started = sum(stats.takeovers_by_rule.values())
    assert started == sum(query for in_control, query, _ in decisions if not in_control)


def test_hgdaggers_score_is_finite_and_above_one_exactly_where_its_rules_fire():
    from sdagger_cli.algorithms.hgdagger import danger, unsafe_rule

    params = get_algorithm("hgdagger").Params()
    for margin in (-0.2, 0.0, 1e-9, 0.5, 1.5, 2.0, 3.5):
        for seconds in (0.0, 1e-9, 1.0, 2.0, 5.0, math.inf):
            score, rule = danger(margin, seconds, params)
            assert math.isfinite(score) and score >= 0
            assert (score > 1) == bool(unsafe_rule(margin, seconds, params))
            assert rule in ("margin", "heading")
    # nearer the edge, or reaching it sooner, never scores lower
    assert danger(0.5, 5.0, params)[0] > danger(1.0, 5.0, params)[0]
    assert danger(3.0, 0.5, params)[0] > danger(3.0, 1.0, params)[0]


def test_thriftydaggers_score_ranks_novelty_and_risk_alike_within_zero_and_one():
    """The larger of the doubt's rank and the risk's (low Q_risk ranking high) among the solo
    drive: finite, in [0, 1], never lower for more doubt or less Q_risk, and states beyond
    every solo state on either rule rank above all of them and apart (no tie at the top)."""
    from sdagger_cli.algorithms.thrifty_rules import novelty_risk_rank

    doubts, risks = np.linspace(0.0, 0.1, 50), np.linspace(0.2, 1.0, 50)
    grid = [(d, q) for d in (-1.0, 0.0, 0.03, 0.05, 0.1, 5.0, math.inf)
            for q in (-1.0, 0.2, 0.5, 0.9, 1.0, 2.0)]
    for doubt, risk in grid:
        score, rule = novelty_risk_rank(doubt, risk, doubts, risks)
        assert 0.0 <= score <= 1.0 and rule in ("novelty", "risk")
        assert novelty_risk_rank(doubt + 0.01, risk, doubts, risks)[0] >= score
        assert novelty_risk_rank(doubt, risk - 0.01, doubts, risks)[0] >= score
    top = max(novelty_risk_rank(d, q, doubts, risks)[0] for d, q in zip(doubts, risks,
                                                                         strict=True))
    beyond = [novelty_risk_rank(d, 0.9, doubts, risks) for d in (0.2, 1.0, 5.0)]
    assert [rule for _, rule in beyond] == ["novelty"] * 3
    assert top < beyond[0][0] < beyond[1][0] < beyond[2][0] < 1.0
    riskier = [novelty_risk_rank(0.0, q, doubts, risks) for q in (0.1, 0.0)]
    assert [rule for _, rule in riskier] == ["risk"] * 2
    assert top < riskier[0][0] < riskier[1][0] < 1.0
    assert novelty_risk_rank(5.0, None, doubts, None)[1] == "novelty"  # no Q_risk yet
    tied = np.array([0.0, 0.0, 0.0, 1.0])  # a solo drive with ties ranks them at their mid-rank
    assert novelty_risk_rank(0.0, None, tied, None)[0] == pytest.approx(3 / 8)


def test_without_the_tail_fill_no_state_is_forced():
    """``loop.budget_fill=top``: the gate queries only by score, even at the horizon's end (the
    rollout labels the rest after the drive); equal scores are then never queried."""
    flat = BudgetGate(10, 100, tail_fill=False)
    assert sum(offer_all(flat, np.zeros(100))) == 0 and flat.filled == 0
    rising = BudgetGate(10, 100, tail_fill=False)
    assert sum(offer_all(rising, np.arange(100.0))) == 10 and rising.filled == 0
    flat.filled_by(10)
    assert flat.filled == 10 and flat.remaining_budget == 0


@pytest.mark.parametrize("algo", ["safedagger", "selective", "random", "oracle"])
def test_the_top_fill_labels_the_highest_scoring_passed_states_after_the_drive(env, algo):
    """Under ``budget_fill=top`` a round still spends exactly T within the horizon; what the
    gate did not query by the horizon's end is labelled after the drive, and counted as fills,
    and the expert calls that scored a state it then labelled are no longer calls."""
    algorithm = make(algo, "loop.protocol=budget", "loop.budget_fill=top")
    plan = (algorithm.begin_iteration(1, {"per_class": {
        name: {"weakness": 0.0, "mean_l2": 2.0} for name in CLASS_NAMES}}, None)
        if algo == "selective" else Plan())
    budget, horizon = 12, round_horizon(12, algorithm.config.loop.query_rate)
    samples, stats = collect(algorithm, plan, env, WobblingLearner(env),
                             Expert(env.track, algorithm.config.expert), budget,
                             np.random.default_rng(0), 10_000)
    assert stats.queries == budget == len(samples) and not stats.capped
    filled = stats.columns["budget_filled"]
    assert stats.steps == horizon if filled else stats.steps <= horizon
    if algo == "safedagger":  # P(unsafe) is 0.1 everywhere: the gate never fires on a tie,
        assert filled == budget and stats.handovers == 0  # so the fill labels all T after it
    if algo == "oracle":  # asked at every state: each is a label or a call, never both
        assert stats.expert_calls == stats.steps - stats.queries
