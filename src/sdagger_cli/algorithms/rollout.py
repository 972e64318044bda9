"""The rollout engine: the interactive rollout of one aggregation iteration (Algorithm 1, lines
"while k <= T"), the one loop every algorithm's data comes through, and the learner's drive
alone that algorithms calibrate on. The algorithm interface it drives is
:mod:`sdagger_cli.algorithms.base`."""

from __future__ import annotations

import numpy as np

from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.budget import BudgetGate, pool_choice
from sdagger_cli.algorithms.types import CollectStats, Decision, Plan, StepView
from sdagger_cli.config.schema import Config, round_horizon
from sdagger_cli.data.drives import SoloDrive
from sdagger_cli.data.samples import CAMERA_NAMES, Samples, profile_length, record_state
from sdagger_cli.labels import trajectory_class
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import Fleet


def collect(algorithm: Algorithm, plan: Plan, env: TrackEnv, learner, expert: Expert,
            budget: int, rng: np.random.Generator,
            max_steps: int) -> tuple[Samples, CollectStats]:
    """Drive until ``budget`` states are queried (or ``max_steps`` car-steps in all): the
    learner or ``expert`` drives as ``algorithm.decide(step, plan)`` says; queried states are
    labelled by ``expert``. ``loop.rollout_cars`` cars (``env`` the first) drive side by side,
    all observed in every round and decided in order, so the query that reaches ``budget``
    ends the iteration on the spot. An algorithm that collects without the rollout
    (:meth:`Algorithm.gather`) collects instead."""
    gathered = algorithm.gather(plan, env, learner, expert, budget, rng, max_steps)
    if gathered is not None:
        return gathered
    config = algorithm.config
    if algorithm.budget_matched and config.loop.protocol == "budget_pool":
        return _collect_pool(algorithm, plan, env, learner, expert, budget, rng)
    horizon = round_horizon(budget, config.loop.query_rate)
    top_fill = algorithm.budget_matched and config.loop.budget_fill == "top"
    gate = (BudgetGate(budget, horizon, tail_fill=not top_fill)
            if algorithm.budget_matched else None)
    if top_fill:
        max_steps = min(max_steps, horizon)
    # top: each offered state not queried, as (its score, what _label_kept needs, whether the
    # expert was consulted to score it)
    passed: list[tuple[float, tuple, bool]] = []
    fleet = Fleet.on_track(env.track, config, config.loop.rollout_cars, rng, first=env)
    stats = _new_stats(algorithm)
    parts: list[Samples] = []
    previous_driver: list[str | None] = [None] * len(fleet)
    in_control = [False] * len(fleet)

    def done() -> bool:
        return stats.queries >= budget or stats.steps >= max_steps

    while not done():
        frames, speeds = fleet.observe()
        output = learner.act(frames, speeds)
        risks = algorithm.round_risk(frames, speeds, output, plan)
        for k, car in enumerate(fleet.cars):
            if done():
                break
            step = StepView(output.row(k), lambda car=car: expert.act(car.state), rng, car,
                            in_control[k], None if risks is None else float(risks[k]))
            if gate is None:
                decision = algorithm.decide(step, plan)
            elif in_control[k] and algorithm.budget_interventions:
                decision = algorithm.budget_decision(step, plan, gate.take())
            else:
                score = algorithm.gate_score(step, plan)
                decision = algorithm.budget_decision(step, plan, gate.offer(score))
                if top_fill and not decision.query:
                    passed.append((float(score), (frames[k], speeds[k], car.state, step.action),
                                   step.expert_consulted))
            if decision.query:
                expert_action = step.expert_action()
                parts.append(record_state(car, expert_action, config,
                                          config.loop.query_cameras))
                true_class = int(trajectory_class(
                    step.action, expert_action, expert.maneuver(car.state, config.labels),
                    config.labels))
                _count_query(stats, true_class, decision.trigger_class)
            elif decision.expert_drives or step.expert_consulted:
                stats.expert_calls += 1
            if decision.rule:
                stats.takeovers_by_rule[decision.rule] = (
                    stats.takeovers_by_rule.get(decision.rule, 0) + 1)
            if stats.handbacks is not None:
                stats.handbacks += decision.hand_back
            driver = "expert" if decision.expert_drives else "policy"
            if previous_driver[k] is not None and driver != previous_driver[k]:
                stats.handovers += 1
            previous_driver[k] = driver
            in_control[k] = decision.expert_drives and not decision.hand_back
            if decision.executed is not None:
                action = decision.executed
            else:
                action = step.expert_action() if decision.expert_drives else step.action
            _, left_road = fleet.step(k, action)
            algorithm.after_step(k, step, decision, action, left_road, plan)
            stats.steps += 1
            if left_road:
                stats.offroad_events += 1
                previous_driver[k] = None
                in_control[k] = False
    if top_fill and stats.queries < budget:
        _fill_top(passed, budget - stats.queries, parts, expert, config, stats, gate)
    stats.capped = stats.queries < budget
    if gate is not None:
        stats.columns = {"budget_filled": gate.filled, "budget_threshold": gate.threshold}
    return _samples(parts, config), stats


def _fill_top(passed: list[tuple[float, tuple, bool]], missing: int, parts: list[Samples],
              expert: Expert, config: Config, stats: CollectStats, gate: BudgetGate) -> None:
    """``loop.budget_fill=top``: after the drive, the ``missing`` highest-scoring states the
    gate passed over are labelled (the earlier first among equal scores, as the pool ranks),
    counted as fills; an expert call made to score one of them becomes its label."""
    chosen = pool_choice([score for score, _, _ in passed], missing)
    for index in chosen:
        _, kept, consulted = passed[index]
        parts.append(_label_kept(*kept, expert, config, stats))
        stats.expert_calls -= consulted
    gate.filled_by(len(chosen))


def _collect_pool(algorithm: Algorithm, plan: Plan, env: TrackEnv, learner, expert: Expert,
                  budget: int, rng: np.random.Generator) -> tuple[Samples, CollectStats]:
    """``loop.protocol=budget_pool`` (algorithms.budget): the learner drives the round's
    horizon alone, the expert never drives; then the ``budget`` states of the highest
    :meth:`Algorithm.gate_score` are labelled. Each state is scored on its own (there is no
    intervention) with the algorithm's :meth:`Algorithm.round_risk`, and every step is passed
    to :meth:`Algorithm.after_step` as the learner's (ThriftyDAgger keeps them for Q_risk). A
    state is kept as the policy saw it (its front ROI and speed profile, LoopConfig refuses
    other query cameras) with the car's state, which is all the expert's label needs
    (sim.expert.Expert.act)."""
    config = algorithm.config
    fleet = Fleet.on_track(env.track, config, config.loop.rollout_cars, rng, first=env)
    stats = _new_stats(algorithm)
    scores, kept, consulted = [], [], []
    for count in fleet.batches(round_horizon(budget, config.loop.query_rate)):
        frames, speeds = fleet.observe(count)
        output = learner.act(frames, speeds)
        risks = algorithm.round_risk(frames, speeds, output, plan)
        for k in range(count):
            car = fleet.cars[k]
            step = StepView(output.row(k), lambda car=car: expert.act(car.state), rng, car,
                            risk=None if risks is None else float(risks[k]))
            scores.append(float(algorithm.gate_score(step, plan)))
            consulted.append(step.expert_consulted)
            kept.append((frames[k], speeds[k], car.state, step.action))
            _, left_road = fleet.step(k, step.action)
            algorithm.after_step(k, step, Decision(expert_drives=False, query=False),
                                 step.action, left_road, plan)
            stats.steps += 1
            stats.offroad_events += left_road
    chosen = pool_choice(scores, budget)
    parts = [_label_kept(*kept[index], expert, config, stats) for index in chosen]
    stats.expert_calls = sum(consulted) - sum(consulted[index] for index in chosen)
    stats.capped = stats.queries < budget
    stats.columns = {"budget_filled": 0,
                     "budget_threshold": min(scores[index] for index in chosen) if chosen else None}
    return _samples(parts, config), stats


def drive_alone(env: TrackEnv, learner, config: Config, rng: np.random.Generator,
                steps: int, keep_observations: bool = False) -> SoloDrive:
    """Let the learner drive ``steps`` car-steps alone (``loop.rollout_cars`` cars, ``env`` the
    first) and keep its class probabilities and doubt: the states its aggregation rollout will
    meet, without asking the expert anything."""
    fleet = Fleet.on_track(env.track, config, config.loop.rollout_cars, rng, first=env)
    outputs, frames, speeds, cars, left = [], [], [], [], []
    for count in fleet.batches(steps):
        observation = fleet.observe(count)
        outputs.append(learner.act(*observation))
        if keep_observations:
            frames.append(observation[0])
            speeds.append(observation[1])
            cars.extend(range(count))
        for k in range(count):
            left.append(fleet.step(k, outputs[-1].actions[k])[1])
    doubt = None if outputs[0].doubt is None else np.concatenate([o.doubt for o in outputs])
    drive = SoloDrive(np.concatenate([o.class_probs for o in outputs]), doubt)
    if keep_observations:
        drive.actions = np.concatenate([o.actions for o in outputs])
        drive.frames, drive.speeds = np.concatenate(frames), np.concatenate(speeds)
        drive.car, drive.left_road = np.array(cars), np.array(left, bool)
    return drive


def _label_kept(frame: np.ndarray, speed: np.ndarray, state, action: np.ndarray,
                expert: Expert, config: Config, stats: CollectStats) -> Samples:
    """A kept state labelled by the expert as :func:`record_state` labels a front-camera
    query, counted in ``stats``."""
    expert_action = np.asarray(expert.act(state), np.float64)
    maneuver = expert.maneuver(state, config.labels)
    _count_query(stats, int(trajectory_class(action, expert_action, maneuver, config.labels)))
    return Samples(images=frame[None], speeds=speed[None],
                   actions=np.asarray(expert_action, np.float32)[None],
                   classes=np.array([maneuver], np.int64),
                   camera=np.array([CAMERA_NAMES.index("front")], np.int8),
                   s=np.array([state.s], np.float32),
                   lateral=np.array([state.lateral], np.float32))


def _new_stats(algorithm: Algorithm) -> CollectStats:
    """A round's empty bookkeeping: every take-over rule of ``algorithm`` counted from 0."""
    return CollectStats(takeovers_by_rule=dict.fromkeys(algorithm.rules, 0),
                        handbacks=0 if algorithm.rules else None)


def _count_query(stats: CollectStats, true_class: int, trigger: int = -1) -> None:
    """One labelled state in ``stats``: by its true class, and by the class that triggered it
    (``trigger``; -1: its true class)."""
    stats.queries += 1
    stats.true_classes[true_class] += 1
    stats.queries_by_class[trigger if trigger >= 0 else true_class] += 1


def _samples(parts: list[Samples], config: Config) -> Samples:
    """A round's labelled samples in order (an empty set of the ROI's shape without any)."""
    roi = config.camera.roi_height, config.camera.roi_width
    return Samples.concat(parts) if parts else Samples.empty(roi, profile_length(config))
