"""Scaled l2 metric (paper Eq. l2_norm_metric) and the 7 trajectory classes (Eq. multi-class)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdagger_cli.config import LabelsConfig, load_config
from sdagger_cli.labels import (
    CLASS_NAMES,
    SAFE,
    maneuver_class,
    scaled_l2,
    trajectory_class,
)

CFG = LabelsConfig()
DEG = math.radians


def test_shipped_labels_config_is_the_default():
    assert load_config().labels == CFG


def test_class_names_follow_the_paper_order():
    # Paper classes 1..7 are our indices 0..6.
    assert CLASS_NAMES == ("safe", "LL", "HL", "LR", "HR", "LS", "HS")
    assert SAFE == 0


@pytest.mark.parametrize(
    ("policy", "expert", "expected"),
    [
        ((DEG(0.25), 10.0), (0.0, 10.0), 0.5),  # 0.25 deg of steering alone
        ((0.0, 11.0), (0.0, 10.0), 0.5),  # 1 m/s alone
        ((0.0, 9.0), (0.0, 10.0), 0.5),  # sign does not matter
        ((DEG(-0.25), 10.0), (0.0, 10.0), 0.5),
        ((DEG(0.5), 10.0), (0.0, 10.0), 1.0),  # linear in the error
        ((0.0, 12.0), (0.0, 10.0), 1.0),
        ((DEG(0.25), 11.0), (0.0, 10.0), 0.5 * math.sqrt(2.0)),  # Euclidean combination
        ((DEG(0.75), 14.0), (0.0, 10.0), 0.5 * 5.0),  # 3-4-5 in scaled units
        ((DEG(3.0), 7.0), (DEG(3.0), 7.0), 0.0),
    ],
)
def test_scaled_l2(policy, expert, expected):
    assert float(scaled_l2(policy, expert, CFG)) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_scaled_l2_is_vectorised():
    policy = np.array([[DEG(0.25), 0.0], [0.0, 1.0], [DEG(0.25), 1.0]])
    expert = np.zeros((3, 2))
    out = scaled_l2(policy, expert, CFG)
    assert out.shape == (3,)
    np.testing.assert_allclose(out, [0.5, 0.5, 0.5 * math.sqrt(2)], rtol=1e-12)
    batch = scaled_l2(np.zeros((4, 5, 2)), np.zeros((4, 5, 2)), CFG)
    assert batch.shape == (4, 5)


def test_scaled_l2_follows_its_config():
    cfg = LabelsConfig(steering_deg_at_tau_safe=0.5, speed_at_tau_safe=2.0)
    assert float(scaled_l2((DEG(0.5), 0.0), (0.0, 0.0), cfg)) == pytest.approx(0.5)
    assert float(scaled_l2((0.0, 2.0), (0.0, 0.0), cfg)) == pytest.approx(0.5)


# Expert actions (steering [rad], speed [m/s]) and the unsafe class they give.
# tau_turn = 0.25 deg (strictly above is a turn), tau_speed,turn = 10 m/s and
# tau_speed,straight = 13.75 m/s (at or above is high speed).
MANEUVERS = [
    ((DEG(1.0), 5.0), "LL"),
    ((DEG(1.0), 9.99), "LL"),
    ((DEG(1.0), 10.0), "HL"),  # edge: exactly tau_speed,turn is high
    ((DEG(1.0), 12.0), "HL"),  # 12 m/s is high in a turn ...
    ((DEG(0.2501), 9.0), "LL"),  # just above tau_turn is a left turn
    ((DEG(0.25), 9.0), "LS"),  # edge: exactly tau_turn is straight
    ((DEG(0.25), 12.0), "LS"),  # ... but low on a straight
    ((DEG(-1.0), 5.0), "LR"),
    ((DEG(-1.0), 9.99), "LR"),
    ((DEG(-1.0), 10.0), "HR"),
    ((DEG(-3.0), 20.0), "HR"),
    ((DEG(-0.2501), 9.0), "LR"),
    ((DEG(-0.25), 9.0), "LS"),
    ((0.0, 0.0), "LS"),
    ((0.0, 13.74), "LS"),
    ((0.0, 13.75), "HS"),  # edge: exactly tau_speed,straight is high
    ((DEG(0.2), 13.75), "HS"),
    ((DEG(-0.2), 20.0), "HS"),
]


@pytest.mark.parametrize(("expert", "name"), MANEUVERS)
def test_maneuver_class(expert, name):
    assert CLASS_NAMES[int(maneuver_class(expert, CFG))] == name


def test_maneuver_class_is_vectorised_and_covers_all_unsafe_classes():
    actions = np.array([a for a, _ in MANEUVERS])
    out = maneuver_class(actions, CFG)
    assert out.dtype == np.int64 and out.shape == (len(MANEUVERS),)
    assert [CLASS_NAMES[i] for i in out] == [n for _, n in MANEUVERS]
    assert set(out.tolist()) == {1, 2, 3, 4, 5, 6}


@pytest.mark.parametrize(("expert", "name"), MANEUVERS)
def test_trajectory_class_unsafe_takes_the_expert_maneuver(expert, name):
    # 0.3 deg of steering error -> scaled l2 0.6 > tau_safe: unsafe, classed by the expert.
    policy = (expert[0] + DEG(0.3), expert[1])
    assert CLASS_NAMES[int(trajectory_class(policy, expert, CFG))] == name
    # 1.5 m/s of speed error -> 0.75 > tau_safe.
    policy = (expert[0], expert[1] - 1.5)
    assert CLASS_NAMES[int(trajectory_class(policy, expert, CFG))] == name


@pytest.mark.parametrize(("expert", "_name"), MANEUVERS)
def test_trajectory_class_safe(expert, _name):
    assert int(trajectory_class(expert, expert, CFG)) == SAFE
    # Edge: exactly tau_safe (1 m/s of speed) is still safe; just above is not.
    assert int(trajectory_class((expert[0], expert[1] + 1.0), expert, CFG)) == SAFE
    assert int(trajectory_class((expert[0], expert[1] + 1.001), expert, CFG)) != SAFE
    # 0.2 deg of steering (0.4) and 0.5 m/s (0.25) together: 0.47 <= 0.5, safe.
    assert int(trajectory_class((expert[0] + DEG(0.2), expert[1] + 0.5), expert, CFG)) == SAFE
    # 0.2 deg and 0.7 m/s: sqrt(0.16 + 0.1225) = 0.53 > 0.5, unsafe.
    assert int(trajectory_class((expert[0] + DEG(0.2), expert[1] + 0.7), expert, CFG)) != SAFE


def test_trajectory_class_all_seven_classes_in_one_batch():
    experts = np.array(
        [(0.0, 5.0), (DEG(1), 5), (DEG(1), 11), (DEG(-1), 5), (DEG(-1), 11), (0, 5), (0, 14)]
    )
    policies = experts + np.array([0.0, 2.0])  # 2 m/s off: unsafe ...
    policies[0] = experts[0]  # ... except the first
    out = trajectory_class(policies, experts, CFG)
    assert out.dtype == np.int64
    assert [CLASS_NAMES[i] for i in out] == list(CLASS_NAMES)
