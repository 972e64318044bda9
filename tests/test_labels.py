"""Scaled l2 metric (paper Eq. l2_norm_metric) and the 7 trajectory classes (Eq. multi-class)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sdagger_cli.config.load import load_config
from sdagger_cli.config.world import LabelsConfig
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
def test_trajectory_class_unsafe_takes_the_states_maneuver(expert, name):
    # The expert's full command (feedback included) is the label; the class is the state's
    # maneuver, here one whose feed-forward is the opposite turn: the class follows the road.
    label = (-expert[0], expert[1])
    maneuver = maneuver_class(expert, CFG)
    # 0.3 deg of steering error -> scaled l2 0.6 > tau_safe: unsafe, classed by the maneuver.
    policy = (label[0] + DEG(0.3), label[1])
    assert CLASS_NAMES[int(trajectory_class(policy, label, maneuver, CFG))] == name
    # 1.5 m/s of speed error -> 0.75 > tau_safe.
    policy = (label[0], label[1] - 1.5)
    assert CLASS_NAMES[int(trajectory_class(policy, label, maneuver, CFG))] == name


@pytest.mark.parametrize(("expert", "_name"), MANEUVERS)
def test_trajectory_class_safe(expert, _name):
    m = maneuver_class(expert, CFG)
    assert int(trajectory_class(expert, expert, m, CFG)) == SAFE
    # Edge: exactly tau_safe (1 m/s of speed) is still safe; just above is not.
    assert int(trajectory_class((expert[0], expert[1] + 1.0), expert, m, CFG)) == SAFE
    assert int(trajectory_class((expert[0], expert[1] + 1.001), expert, m, CFG)) != SAFE
    # 0.2 deg of steering (0.4) and 0.5 m/s (0.25) together: 0.47 <= 0.5, safe.
    assert int(trajectory_class((expert[0] + DEG(0.2), expert[1] + 0.5), expert, m, CFG)) == SAFE
    # 0.2 deg and 0.7 m/s: sqrt(0.16 + 0.1225) = 0.53 > 0.5, unsafe.
    assert int(trajectory_class((expert[0] + DEG(0.2), expert[1] + 0.7), expert, m, CFG)) != SAFE


def test_trajectory_class_all_seven_classes_in_one_batch():
    experts = np.array(
        [(0.0, 5.0), (DEG(1), 5), (DEG(1), 11), (DEG(-1), 5), (DEG(-1), 11), (0, 5), (0, 14)]
    )
    policies = experts + np.array([0.0, 2.0])  # 2 m/s off: unsafe ...
    policies[0] = experts[0]  # ... except the first
    out = trajectory_class(policies, experts, maneuver_class(experts, CFG), CFG)
    assert out.dtype == np.int64
    assert [CLASS_NAMES[i] for i in out] == list(CLASS_NAMES)


# ------------------------------------------------------------------ classes follow the road


@pytest.fixture(scope="module")
def d0():
    """A D0 of 1500 samples (front camera), with its track."""
    from sdagger_cli.data.collect import collect_expert_data
    from sdagger_cli.sim.fleet import make_env

    config = load_config([])
    return collect_expert_data(config, 1500, np.random.default_rng(0)), make_env("train", config)


def test_samples_on_straight_pieces_are_straight_but_for_the_last_l_ref(d0):
    """The class is the road's (expert.feed_forward), not the perturbed drive's: on a straight
    piece alpha is 0 until the tangent l_ref ahead enters the next arc. So every straight
    sample farther than l_ref from the arc is LS or HS, and at least 98.5% of all straight
    samples are (on this track the last l_ref = 1 m is 1.05% of the straight length)."""
    samples, env = d0
    track, l_ref = env.track, env.cfg.expert.l_ref
    pieces = [track.pieces[track.piece_index(float(s))] for s in samples.s]
    straight = np.array([not p.is_arc for p in pieces])
    to_end = np.array([p.s0 + p.length - (float(s) % track.length)
                       for p, s in zip(pieces, samples.s, strict=True)])
    straight_class = np.isin(samples.classes, [CLASS_NAMES.index("LS"), CLASS_NAMES.index("HS")])
    far = straight & (to_end > l_ref + 1e-3)
    assert far.sum() > 400 and straight_class[far].all()
    assert straight_class[straight].mean() >= 0.985


@pytest.mark.parametrize("radius, side", [(25.0, "left"), (200.0, "right"), (300.0, "left")])
def test_an_arc_is_classed_by_its_alpha_against_tau_turn(radius, side):
    """On an arc alpha = l_ref / R: a turn when above tau_turn (0.25 deg), else straight
    (R = 300 m gives 0.19 deg), whatever the car's offset and heading error."""
    from sdagger_cli.sim.expert import CarState, Expert
    from sdagger_cli.sim.track import Track
    from sdagger_cli.sim.track_file import parse_track_spec

    spec = parse_track_spec({"name": "arc", "width": 7.0,
                             "start": {"x": 0.0, "y": 0.0, "heading_deg": 0.0},
                             "segments": [{side: {"radius": radius, "angle_deg": 360}}]},
                            "arc.yaml")
    config = load_config([])
    expert = Expert(Track(spec), config.expert)
    alpha_deg = math.degrees(config.expert.l_ref / radius)
    turn = alpha_deg > CFG.tau_turn_deg
    for lateral, course, speed in ((0.0, 0.0, 8.0), (1.5, 0.1, 3.0), (-1.5, -0.1, 14.0)):
        state = CarState(0.0, 0.0, 0.0, speed, s=30.0, lateral=lateral, course=course)
        alpha, command = expert.feed_forward(state)
        assert abs(math.degrees(abs(alpha)) - alpha_deg) < 1e-9
        high = command >= (CFG.tau_speed_turn if turn else CFG.tau_speed_straight)
        direction = ("L" if side == "left" else "R") if turn else "S"
        assert CLASS_NAMES[expert.maneuver(state, CFG)] == "LH"[high] + direction
