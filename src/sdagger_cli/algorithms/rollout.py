"""The rollout engine: the interactive rollout of one aggregation iteration (Algorithm 1, lines
"while k <= T"), the one loop every algorithm's data comes through, and the learner's drive
alone that algorithms calibrate on. The algorithm interface it drives is
:mod:`sdagger_cli.algorithms.base`."""

from __future__ import annotations

import numpy as np

from sdagger_cli.algorithms.base import Algorithm
from sdagger_cli.algorithms.types import CollectStats, Plan, StepView
from sdagger_cli.config.schema import Config
from sdagger_cli.data.drives import OwnDrive
from sdagger_cli.data.samples import Samples, profile_length, record_state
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
    fleet = Fleet.on_track(env.track, config, config.loop.rollout_cars, rng, first=env)
    stats = CollectStats(takeovers_by_rule=dict.fromkeys(algorithm.rules, 0),
                         handbacks=0 if algorithm.rules else None)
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
            decision = algorithm.decide(step, plan)
            if decision.query:
                expert_action = step.expert_action()
                parts.append(record_state(car, expert_action, config,
                                          config.loop.query_cameras))
                true_class = int(trajectory_class(
                    step.action, expert_action, expert.maneuver(car.state, config.labels),
                    config.labels))
                stats.queries += 1
                stats.true_classes[true_class] += 1
                trigger = decision.trigger_class if decision.trigger_class >= 0 else true_class
                stats.queries_by_class[trigger] += 1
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
    stats.capped = stats.queries < budget
    roi = config.camera.roi_height, config.camera.roi_width
    samples = Samples.concat(parts) if parts else Samples.empty(roi, profile_length(config))
    return samples, stats


def drive_alone(env: TrackEnv, learner, config: Config, rng: np.random.Generator,
                steps: int, keep_observations: bool = False) -> OwnDrive:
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
    drive = OwnDrive(np.concatenate([o.class_probs for o in outputs]), doubt)
    if keep_observations:
        drive.actions = np.concatenate([o.actions for o in outputs])
        drive.frames, drive.speeds = np.concatenate(frames), np.concatenate(speeds)
        drive.car, drive.left_road = np.array(cars), np.array(left, bool)
    return drive


