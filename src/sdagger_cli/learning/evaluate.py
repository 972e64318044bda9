"""Closed-loop evaluation and the per-class statistics of section Training.

:func:`evaluate_closed_loop`: the learned policy drives alone; at every visited state the
expert's action is computed but not executed. Reported: the mean scaled l2 (Eq. l2_norm_metric,
labels.scaled_l2), the per-class statistics below over the visited states, the class head's
quality as an unsafe detector (:func:`detector_metrics`), and the closed-loop figures the paper
lacks: off-road events per km, mean |lateral offset|, distance driven, the longest stretch
without leaving the road (``full_laps`` of it) and the share of full laps: a lap attempt ends
either as a clean lap (a whole lap driven without leaving the road) or on leaving the road, so
``full_lap_share`` = clean laps / (clean laps + off-road events). On leaving the road the event
is counted and the car restarts at a random pose (the rng's).

:func:`validation_report`: on a pre-collected set, per maneuver class the mean l2, sigma and the
weakness coefficient c_i = N_L2,i / N_i * mu_L2,i (Eq. class_weak), N_L2,i being the class's
samples whose l2 lies within one sigma of its mean (:func:`class_statistics`).
"""

from __future__ import annotations

import time
from contextlib import contextmanager, nullcontext

import numpy as np
import torch

from sdagger_cli.config.schema import Config
from sdagger_cli.config.world import LabelsConfig
from sdagger_cli.data.samples import Samples
from sdagger_cli.labels import CLASS_NAMES, SAFE, scaled_l2, scaled_parts
from sdagger_cli.learning.figures import ClosedLoopEvaluation, DetectorFigures
from sdagger_cli.learning.policy import Policy
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import Fleet, make_env


def class_statistics(l2: np.ndarray, maneuver: np.ndarray, unsafe: np.ndarray) -> dict[str, dict]:
    """Per class: count N_i, mean mu, population sigma, N_L2,i (|l2 - mu| <= sigma) and the
    weakness coefficient c_i = N_L2,i / N_i * mu (Eq. class_weak; 0 for an empty class).

    A class LL..HS is a maneuver segment (labels.maneuver_class): it holds every sample of
    that maneuver, safe or not, as the paper's table "Coefficient of weakness" needs (LS and HS
    are low there *because* D0 is biased towards them and their l2 is low). "safe" holds the
    samples within tau_safe, whatever their maneuver.
    """
    l2, maneuver = np.asarray(l2, np.float64), np.asarray(maneuver)
    members = {name: maneuver == i for i, name in enumerate(CLASS_NAMES) if i != SAFE}
    members = {CLASS_NAMES[SAFE]: ~np.asarray(unsafe, bool), **members}
    out = {}
    for name in CLASS_NAMES:
        values = l2[members[name]]
        if len(values) == 0:
            out[name] = {"count": 0, "mean_l2": None, "sigma": None, "n_within": 0, "weakness": 0.0}
            continue
        mu, sigma = float(values.mean()), float(values.std())
        within = int(np.sum(np.abs(values - mu) <= sigma + 1e-12))
        out[name] = {
            "count": int(len(values)),
            "mean_l2": mu,
            "sigma": sigma,
            "n_within": within,
            "weakness": within / len(values) * mu,
        }
    return out


def detector_metrics(p_unsafe: np.ndarray, unsafe: np.ndarray,
                     threshold: float = 0.5) -> DetectorFigures:
    """How well P(unsafe) detects the truly unsafe states (Eq. l2_norm_metric): precision and
    recall of the rule P(unsafe) > ``threshold`` (the paper's 0.5), and the threshold-free
    AUROC (Mann-Whitney U / (n_unsafe n_safe)). None where a figure is undefined."""
    from scipy.stats import mannwhitneyu

    p_unsafe, unsafe = np.asarray(p_unsafe, np.float64), np.asarray(unsafe, bool)
    flagged = p_unsafe > threshold
    hits = int(np.sum(flagged & unsafe))
    n_unsafe, n_safe = int(unsafe.sum()), int((~unsafe).sum())
    auroc = None
    if n_unsafe and n_safe:
        u = mannwhitneyu(p_unsafe[unsafe], p_unsafe[~unsafe], method="asymptotic").statistic
        auroc = float(u) / (n_unsafe * n_safe)
    return DetectorFigures(
        precision=hits / int(flagged.sum()) if flagged.any() else None,
        recall=hits / n_unsafe if n_unsafe else None,
        auroc=auroc,
        flagged_share=float(flagged.mean()) if len(flagged) else None,
    )


def validation_report(policy: Policy, samples: Samples, labels: LabelsConfig) -> dict:
    """The policy on a pre-collected labelled set: mean l2, the share of unsafe samples and
    :func:`class_statistics` over the samples' maneuver classes."""
    predicted = policy.predict(samples).actions
    l2 = scaled_l2(predicted, samples.actions, labels)
    unsafe = l2 > labels.tau_safe
    return {
        "mean_l2": float(l2.mean()),
        "samples": int(len(samples)),
        "unsafe_share": float(unsafe.mean()),
        "per_class": class_statistics(l2, samples.classes, unsafe),
    }


@contextmanager
def torch_threads(n: int):
    """Run a block with ``n`` torch threads, then restore (small-batch inference is fastest,
    and immune to CPU contention, on one thread)."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def evaluate_closed_loop(
    policy: Policy,
    config: Config,
    rng: np.random.Generator,
    track="train",
    samples: int | None = None,
    keep_states: bool = False,
) -> ClosedLoopEvaluation:
    """The policy drives ``samples`` steps in all (default ``eval.samples``) alone on ``track``.

    ``eval.cars`` cars drive side by side (a Fleet, one batched inference per step),
    samples / cars steps each; with one car this is the paper's single run. The expert's
    action at every visited state also measures the class head as an unsafe detector
    (:func:`detector_metrics`), at no extra cost. ``keep_states`` keeps its ``states``: per
    step x, y, l2 and unsafe (numpy arrays; the paper's Fig. 3 draws them on the track).
    """
    n = config.eval.samples if samples is None else samples
    n_cars = max(1, min(config.eval.cars, n))
    fleet = Fleet.on_track(track, config, n_cars, rng)
    expert = Expert(fleet.track, config.expert)
    start = time.perf_counter()
    policy_actions = np.empty((n, 2))
    expert_actions = np.empty((n, 2))
    lateral = np.empty(n)
    maneuver = np.empty(n, np.int64)
    position = np.empty((n, 2))
    p_unsafe = np.empty(n)
    events, distance = 0, 0.0
    stretch = np.zeros(n_cars)
    longest = np.zeros(n_cars)
    lap = fleet.track.length
    clean_laps = 0
    k = 0
    with torch_threads(1) if policy.device.type == "cpu" else nullcontext():
        for count in fleet.batches(n):
            rows = slice(k, k + count)
            states = [car.state for car in fleet.cars[:count]]
            labelled = [expert.act_and_maneuver(state, config.labels) for state in states]
            expert_actions[rows] = [action for action, _ in labelled]
            maneuver[rows] = [m for _, m in labelled]
            lateral[rows] = [state.lateral for state in states]
            position[rows] = [(state.x, state.y) for state in states]
            output = fleet.act(policy, count)
            policy_actions[rows] = output.actions
            p_unsafe[rows] = 1.0 - output.class_probs[:, SAFE]
            for i in range(count):
                ds, left_road = fleet.step(i, policy_actions[k + i])
                distance += ds
                stretch[i] += ds
                if left_road:
                    events += 1
                    longest[i] = max(longest[i], stretch[i])
                    clean_laps += int(stretch[i] // lap)
                    stretch[i] = 0.0
            k += count
    longest = np.maximum(longest, stretch)
    clean_laps += int(np.sum(stretch // lap))
    attempts = clean_laps + events
    l2 = scaled_l2(policy_actions, expert_actions, config.labels)
    parts = scaled_parts(policy_actions, expert_actions, config.labels).mean(axis=0)
    unsafe = l2 > config.labels.tau_safe
    error = policy_actions - expert_actions
    km = distance / 1000.0
    result = ClosedLoopEvaluation(
        track=fleet.track.name,
        samples=n,
        cars=n_cars,
        mean_l2=float(l2.mean()),
        l2_steering=float(parts[0]),
        l2_speed=float(parts[1]),
        unsafe_share=float(unsafe.mean()),
        per_class=class_statistics(l2, maneuver, unsafe),
        detector=detector_metrics(p_unsafe, unsafe),
        mean_abs_steering_error_deg=float(np.degrees(np.abs(error[:, 0])).mean()),
        mean_abs_speed_error_ms=float(np.abs(error[:, 1]).mean()),
        mean_speed_ms=float(distance / (n * config.env.dt)),
        offroad_events=events,
        offroad_per_km=events / km if km > 0 else None,
        mean_abs_lateral_m=float(np.abs(lateral).mean()),
        distance_m=float(distance),
        longest_stretch_m=float(longest.max()),
        full_laps=int(longest.max() // lap),
        clean_laps=clean_laps,
        full_lap_share=clean_laps / attempts if attempts else None,
        wall_s=time.perf_counter() - start,
    )
    if keep_states:
        result.states = {"x": position[:, 0].astype(np.float32),
                         "y": position[:, 1].astype(np.float32),
                         "l2": l2.astype(np.float32), "unsafe": unsafe}
    return result


def lap_test(policy: Policy, config: Config, track="train", max_steps: int = 20000) -> dict:
    """One car from the start line (no jitter): does the policy drive a full lap on the road?"""
    fleet = Fleet([make_env(track, config)], restart_off_road=False)
    env = fleet.cars[0]
    env.place(0.0, 0.0, 0.0, config.env.start_speed)
    progress, steps, lateral = 0.0, 0, 0.0
    with torch_threads(1) if policy.device.type == "cpu" else nullcontext():
        while progress < env.track.length and steps < max_steps and not env.off_road:
            ds, _ = fleet.step(0, fleet.act(policy).actions[0])
            progress += ds
            steps += 1
            lateral = max(lateral, abs(env.state.lateral))
    return {
        "full_lap": bool(progress >= env.track.length and not env.off_road),
        "progress_m": float(progress),
        "steps": steps,
        "lap_time_s": steps * config.env.dt,
        "max_abs_lateral_m": float(lateral),
        "left_road": bool(env.off_road),
    }
