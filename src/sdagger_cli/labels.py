"""Trajectory classes (paper Eq. multi-class) and the scaled l2 metric (Eq. l2_norm_metric).

The one implementation of each; every other module calls these.
"""

from __future__ import annotations

import numpy as np

from sdagger_cli.config.world import LabelsConfig

CLASS_NAMES = ("safe", "LL", "HL", "LR", "HR", "LS", "HS")
"""Index i is the paper's class i + 1: Safe, unsafe Low/High-speed Left, Right, Straight."""
UNSAFE_CLASS_NAMES = CLASS_NAMES[1:]
SAFE = 0


def action_scale(cfg: LabelsConfig) -> np.ndarray:
    """Per-action weights so that 0.25 deg of steering, or 1 m/s of speed, has norm tau_safe.

    Actions are (steering [rad], speed [m/s]); the weights apply to (degrees, m/s).
    """
    return np.array(
        [cfg.tau_safe / cfg.steering_deg_at_tau_safe, cfg.tau_safe / cfg.speed_at_tau_safe]
    )


def scaled_parts(policy_action, expert_action, cfg: LabelsConfig) -> np.ndarray:
    """(..., 2): |steering error| and |speed error| in the units of the scaled l2
    (:func:`action_scale`), whose Euclidean norm is :func:`scaled_l2`: the steering and speed
    parts of Eq. l2_norm_metric."""
    diff = np.asarray(policy_action, dtype=np.float64) - np.asarray(expert_action, np.float64)
    return np.abs(np.stack([np.degrees(diff[..., 0]), diff[..., 1]], axis=-1) * action_scale(cfg))


def scaled_l2(policy_action, expert_action, cfg: LabelsConfig) -> np.ndarray:
    """||pi(phi) - pi*(phi)|| over scaled actions; inputs (..., 2) of (steering rad, speed m/s)."""
    parts = scaled_parts(policy_action, expert_action, cfg)
    return np.sqrt(np.sum(parts * parts, axis=-1))


def maneuver_class(feed_forward, cfg: LabelsConfig) -> np.ndarray:
    """The maneuver class (1..6) of a state: left/right/straight by tau_turn on the road's
    alpha (Eq. SteeringCommand), then low/high speed by tau_speed,turn or tau_speed,straight on
    the expert's speed command (Eq. SpeedCommand).

    ``feed_forward`` is (..., 2) of (alpha, speed command): the paper's expert, whose steering
    *is* alpha, without our feedback terms (expert.Expert.feed_forward), so the class follows
    the road piece the car is on, not how far the car has drifted from it.
    """
    command = np.asarray(feed_forward, dtype=np.float64)
    steering_deg = np.degrees(command[..., 0])
    speed = command[..., 1]
    left = steering_deg > cfg.tau_turn_deg
    right = steering_deg < -cfg.tau_turn_deg
    turning = left | right
    threshold = np.where(turning, cfg.tau_speed_turn, cfg.tau_speed_straight)
    high = speed >= threshold
    base = np.where(left, 1, np.where(right, 3, 5))
    return (base + high).astype(np.int64)


def is_unsafe(policy_action, expert_action, cfg: LabelsConfig) -> np.ndarray:
    """Eq. l2_norm_metric: ||pi - pi*|| > tau_safe."""
    return scaled_l2(policy_action, expert_action, cfg) > cfg.tau_safe


def trajectory_class(policy_action, expert_action, maneuver, cfg: LabelsConfig) -> np.ndarray:
    """Paper Eq. multi-class: 0 (safe) when the scaled l2 <= tau_safe, else the state's
    ``maneuver`` class (1..6, :func:`maneuver_class`)."""
    unsafe = is_unsafe(policy_action, expert_action, cfg)
    return np.where(unsafe, np.asarray(maneuver), SAFE).astype(np.int64)


def predicted_class(class_probs: np.ndarray, unsafe_threshold: float = 0.5) -> int:
    """SAFE when P(unsafe) = 1 - P(safe) <= ``unsafe_threshold`` (0.5: P(safe) >= 0.5), else the
    most probable unsafe class (index into CLASS_NAMES)."""
    if unsafe_probability(class_probs) <= unsafe_threshold:
        return SAFE
    return int(likeliest_unsafe_class(np.asarray(class_probs)[None])[0])


def likeliest_unsafe_class(class_probs: np.ndarray) -> np.ndarray:
    """(B,) the most probable unsafe class of each row of (B, 7) class probabilities."""
    unsafe = np.asarray(class_probs, np.float64).copy()
    unsafe[:, SAFE] = -1.0
    return np.argmax(unsafe, axis=1)


def unsafe_probability(class_probs: np.ndarray) -> np.ndarray:
    """P(unsafe) from the 7-way class head: 1 - P(safe), for one row or a (B, 7) batch."""
    return 1.0 - np.asarray(class_probs, np.float64)[..., SAFE]
