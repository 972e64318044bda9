"""Track files: the loader on every shipped track and on each bad case; geometry queries
against analytic values on a circle; the highway-env road network."""

from __future__ import annotations

import itertools
import math
import re
import shutil

import numpy as np
import pytest
import yaml

from sdagger_cli.config.schema import Config
from sdagger_cli.errors import UserInputError
from sdagger_cli.paths import tracks_dir
from sdagger_cli.sim.env import min_turn_radius
from sdagger_cli.sim.track import CLOSURE_TOLERANCE_M, MAX_PIECE_RAD, Track, check_closure
from sdagger_cli.sim.track_file import load_track, parse_track_spec, shipped_track_names

VEHICLE = Config().vehicle
MIN_RADIUS = min_turn_radius(VEHICLE.length_m, VEHICLE.max_wheel_angle_deg)
SHIPPED = ["test1", "test2", "test3", "train"]  # the paper's protocol
STRESS = ["stress_chicane", "stress_clockwise", "stress_mix", "stress_narrow", "stress_tight"]


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def circle_doc(radius=60.0, width=7.0, pieces=4, angle=90.0, turn="left"):
    return {
        "name": "circle",
        "width": width,
        "start": {"x": 0.0, "y": 0.0, "heading_deg": 0.0},
        "segments": [{turn: {"radius": radius, "angle_deg": angle}} for _ in range(pieces)],
    }


def write(tmp_path, doc, name="track.yaml"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False))
    return path


def load_error(path_or_name, *fragments) -> str:
    """Load expecting a UserInputError whose single-line message names the file and fragments."""
    with pytest.raises(UserInputError) as info:
        load_track(path_or_name, MIN_RADIUS)
    message = str(info.value)
    assert "\n" not in message, f"not one line: {message!r}"
    assert str(path_or_name) in message, f"file not named: {message!r}"
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    assert info.value.exit_code == 2
    return message


# ----------------------------------------------------------------------------- valid files


def test_the_four_tracks_are_shipped():
    assert set(SHIPPED) <= set(shipped_track_names())


def test_the_stress_suite_is_shipped_and_probes_what_it_says():
    """tracks/stress_*.yaml (ours, beyond the paper; tracks/README.md): short enough to
    evaluate cheaply, and each harder than the training track in the way its name says."""
    assert {n for n in shipped_track_names() if n.startswith("stress_")} == set(STRESS)
    train = load_track("train", MIN_RADIUS)
    train_min_radius = min(p.radius for p in train.pieces if p.is_arc)
    tracks = {name: load_track(name, MIN_RADIUS) for name in STRESS}
    for name, track in tracks.items():
        assert 600 <= track.length <= 1200, name
        assert yaml.safe_load((tracks_dir() / f"{name}.yaml").read_text())["description"]
    radii = {name: [p.radius for p in t.pieces if p.is_arc] for name, t in tracks.items()}
    assert min(radii["stress_tight"]) < train_min_radius
    assert tracks["stress_narrow"].width < train.width
    assert tracks["stress_mix"].width < train.width and min(radii["stress_mix"]) < train_min_radius
    net = {name: round(math.degrees(sum(p.curvature * p.length for p in t.pieces)))
           for name, t in tracks.items()}
    assert net["stress_clockwise"] == -360 and net["stress_mix"] == -360
    # The chicane track swaps direction at least six times with at most 10 m between turns.
    pieces = tracks["stress_chicane"].pieces
    swaps = sum(1 for i, p in enumerate(pieces) if p.is_arc and any(
        q.is_arc and q.curvature * p.curvature < 0 and q.s0 - (p.s0 + p.length) <= 10.0
        for q in pieces[i + 1:i + 3]))
    assert swaps >= 6


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_track_loads(name):
    track = load_track(name, MIN_RADIUS)
    assert track.name == name
    assert track.width == pytest.approx(7.0)
    assert 500 < track.length < 5000
    assert all(p.length > 0 for p in track.pieces)
    assert all(p.length * abs(p.curvature) <= MAX_PIECE_RAD + 1e-9 for p in track.pieces)
    assert all(p.radius >= MIN_RADIUS for p in track.pieces if p.is_arc)
    # Pieces are contiguous in position, heading and arc length.
    for a, b in zip(track.pieces, track.pieces[1:], strict=False):
        x, y, h = a.pose(a.length)
        assert b.s0 == pytest.approx(a.s0 + a.length)
        assert (b.x0, b.y0) == pytest.approx((x, y), abs=1e-9)
        assert float(wrap(b.heading0 - h)) == pytest.approx(0.0, abs=1e-12)
    # And the loop closes.
    x0, y0, h0 = track.pose_at(0.0)
    x1, y1, h1 = track.pose_at(track.length - 1e-9)
    assert math.hypot(x1 - x0, y1 - y0) < 0.05
    assert abs(float(wrap(h1 - h0))) < math.radians(0.1)
    mix = track.turn_mix()
    assert sum(mix.values()) == pytest.approx(track.length)


def test_clockwise_and_anticlockwise_tracks_are_shipped():
    net_turns = {}
    for name in SHIPPED:
        track = load_track(name, MIN_RADIUS)
        net_turns[name] = round(math.degrees(sum(p.curvature * p.length for p in track.pieces)))
    assert net_turns["test3"] == -360
    assert net_turns["train"] == 360


def test_train_track_covers_sharp_and_gentle_turns_both_ways():
    track = load_track("train", MIN_RADIUS)
    left = [p.radius for p in track.pieces if p.curvature > 0]
    right = [p.radius for p in track.pieces if p.curvature < 0]
    assert min(left) < 50 and max(left) > 100
    assert min(right) < 50 and max(right) > 100
    assert max(p.length for p in track.pieces if not p.is_arc) > 200


def test_path_works_like_the_name(tmp_path):
    by_name = load_track("train", MIN_RADIUS)
    copy = tmp_path / "my_track.yaml"
    shutil.copy(tracks_dir() / "train.yaml", copy)
    for source in (tracks_dir() / "train.yaml", str(tracks_dir() / "train.yaml"), copy):
        by_path = load_track(source, MIN_RADIUS)
        assert by_path.spec.segments == by_name.spec.segments
        assert by_path.spec.start == by_name.spec.start
        assert by_path.width == by_name.width
        assert by_path.length == by_name.length
        assert by_path.pieces == by_name.pieces


def test_a_minimal_valid_file_loads(tmp_path):
    doc = circle_doc()
    doc["description"] = "a circle"
    track = load_track(write(tmp_path, doc), MIN_RADIUS)
    assert track.name == "circle"


# ----------------------------------------------------------------------------- bad files


def test_unknown_top_level_key(tmp_path):
    doc = circle_doc()
    doc["colour"] = "red"
    load_error(write(tmp_path, doc), "unknown key 'colour'")


def test_unknown_arc_key(tmp_path):
    doc = circle_doc()
    doc["segments"][2]["left"]["bank_deg"] = 3
    load_error(write(tmp_path, doc), "segments[2].left", "unknown key 'bank_deg'")


def test_unknown_start_key(tmp_path):
    doc = circle_doc()
    doc["start"]["z"] = 1.0
    load_error(write(tmp_path, doc), "start", "unknown key 'z'")


def test_unknown_segment_kind(tmp_path):
    doc = circle_doc()
    doc["segments"].insert(1, {"loop": 10.0})
    load_error(write(tmp_path, doc), "segments[1]", "loop")


@pytest.mark.parametrize("field", ["width", "segments", "name", "start"])
def test_missing_top_level_field(tmp_path, field):
    doc = circle_doc()
    del doc[field]
    load_error(write(tmp_path, doc), f"missing field '{field}'")


@pytest.mark.parametrize("field", ["radius", "angle_deg"])
def test_missing_arc_field(tmp_path, field):
    doc = circle_doc()
    del doc["segments"][3]["left"][field]
    load_error(write(tmp_path, doc), "segments[3].left", f"missing field '{field}'")


def test_missing_start_field(tmp_path):
    doc = circle_doc()
    del doc["start"]["heading_deg"]
    load_error(write(tmp_path, doc), "start", "missing field 'heading_deg'")


@pytest.mark.parametrize(
    ("mutate", "fragments"),
    [
        (lambda d: d["segments"][1]["left"].update(radius="sixty"), ["segments[1].left.radius"]),
        (lambda d: d["segments"][1]["left"].update(radius="60"), ["segments[1].left.radius"]),
        (lambda d: d["segments"][1]["left"].update(radius=True), ["segments[1].left.radius"]),
        (lambda d: d["segments"][0]["left"].update(angle_deg=[90]), ["segments[0].left.angle_deg"]),
        (lambda d: d.update(width=True), ["width"]),
        (lambda d: d.update(width="7 m"), ["width"]),
        (lambda d: d["segments"].insert(0, {"straight": "long"}), ["segments[0].straight"]),
        (lambda d: d["segments"].insert(0, {"straight": False}), ["segments[0].straight"]),
        (lambda d: d["start"].update(x="0"), ["start.x"]),
        (lambda d: d.update(segments={"left": 1}), ["segments"]),
        (lambda d: d["segments"].__setitem__(0, 90), ["segments[0]"]),
        (lambda d: d["segments"][0].update(left=60), ["segments[0].left"]),
        (lambda d: d.update(name=3), ["name"]),
    ],
    ids=[
        "radius-word", "radius-quoted-number", "radius-bool", "angle-list", "width-bool",
        "width-string", "straight-string", "straight-bool", "start-string", "segments-mapping",
        "segment-number", "arc-number", "name-number",
    ],
)
def test_wrong_type(tmp_path, mutate, fragments):
    doc = circle_doc()
    mutate(doc)
    load_error(write(tmp_path, doc), *fragments)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 0.0, -60.0])
def test_bad_radius(tmp_path, value):
    doc = circle_doc()
    doc["segments"][1]["left"]["radius"] = value
    load_error(write(tmp_path, doc), "segments[1].left.radius")


@pytest.mark.parametrize("value", [float("nan"), 0.0, -90.0, 400.0])
def test_bad_angle(tmp_path, value):
    doc = circle_doc()
    doc["segments"][1]["left"]["angle_deg"] = value
    load_error(write(tmp_path, doc), "segments[1].left.angle_deg")


@pytest.mark.parametrize("value", [float("nan"), 0.0, -10.0])
def test_bad_straight_length(tmp_path, value):
    doc = circle_doc()
    doc["segments"].insert(2, {"straight": value})
    load_error(write(tmp_path, doc), "segments[2].straight")


def test_nan_start(tmp_path):
    doc = circle_doc()
    doc["start"]["y"] = float("nan")
    load_error(write(tmp_path, doc), "start.y")


def test_radius_below_the_vehicle_minimum_turning_radius(tmp_path):
    assert 7.0 < MIN_RADIUS < 8.0  # highway-env's 5 m car with 35 degree wheels
    too_tight = math.floor(MIN_RADIUS * 10) / 10  # 7.5 m: above half the width, below R_min
    assert too_tight > 7.0 / 2
    message = load_error(write(tmp_path, circle_doc(radius=too_tight)), "segments[0].left.radius")
    assert f"{MIN_RADIUS:.2f}" in message
    # Just above the minimum is fine (the circle closes and does not overlap).
    ok = math.ceil(MIN_RADIUS * 10) / 10
    assert load_track(write(tmp_path, circle_doc(radius=ok), "ok.yaml"), MIN_RADIUS).length == (
        pytest.approx(2 * math.pi * ok)
    )


def test_right_turn_radius_is_checked_too(tmp_path):
    doc = circle_doc(radius=60.0, turn="right")
    doc["segments"][2]["right"]["radius"] = 5.0
    load_error(write(tmp_path, doc), "segments[2].right.radius")


def test_radius_below_half_the_road_width(tmp_path):
    doc = circle_doc(radius=9.0, width=20.0)
    load_error(write(tmp_path, doc), "segments[0].left.radius")


@pytest.mark.parametrize("width", [1.0, 50.0, 0.0, -7.0, float("nan")])
def test_absurd_width(tmp_path, width):
    load_error(write(tmp_path, circle_doc(width=width)), "width")


def test_empty_segment_list(tmp_path):
    doc = circle_doc()
    doc["segments"] = []
    load_error(write(tmp_path, doc), "segments")


def test_loop_that_does_not_close_by_distance(tmp_path):
    doc = circle_doc(radius=60.0)
    doc["segments"].append({"straight": 10.0})  # ends 10 m past the start, heading right
    message = load_error(write(tmp_path, doc), "does not close")
    assert re.search(r"\b10\.00 m\b", message), message
    assert re.search(r"[+-]?0\.00 deg\b", message), message


def test_loop_that_does_not_close_by_heading(tmp_path):
    doc = circle_doc(radius=60.0)
    doc["segments"][3]["left"]["angle_deg"] = 80.0  # 10 degrees short of the start
    message = load_error(write(tmp_path, doc), "does not close")
    gap = 2 * 60.0 * math.sin(math.radians(10.0) / 2)  # chord of the missing 10 degrees
    assert f"{gap:.2f} m" in message, message
    assert "-10.00 deg" in message, message


def test_loop_that_turns_twice(tmp_path):
    # Closes in position and heading but winds around twice: not a simple circuit.
    message = load_error(write(tmp_path, circle_doc(radius=60.0, pieces=8)), "720")
    assert "deg" in message


def dip_layout(depth: float) -> dict:
    """A circuit (net turn +360, all radii 20 m) whose top side dips down towards the bottom
    straight (y = 0): the dip's floor is at y = 60 - depth, running west from x = 120 to 80.
    depth 40: 20 m clear; depth 55: 5 m from the bottom road (overlap without crossing);
    depth 95: the dip's walls cut through the bottom straight twice."""

    def arc(turn):
        return {turn: {"radius": 20.0, "angle_deg": 90.0}}

    b, c, e, g = 60.0, 40.0, 40.0, 40.0
    a = c + 80.0 + e + g
    return {
        "name": "dip",
        "width": 7.0,
        "start": {"x": 0.0, "y": 0.0, "heading_deg": 0.0},
        "segments": [
            {"straight": a}, arc("left"), {"straight": b}, arc("left"), {"straight": c},
            arc("left"), {"straight": depth}, arc("right"), {"straight": e}, arc("right"),
            {"straight": depth}, arc("left"), {"straight": g}, arc("left"), {"straight": b},
            arc("left"),
        ],
    }


@pytest.mark.parametrize("depth", [55.0, 95.0], ids=["touching", "crossing"])
def test_self_overlapping_layout(tmp_path, depth):
    doc = dip_layout(depth)
    path = write(tmp_path, doc)
    # First make sure the layout really closes as a simple (+360 degree) circuit ...
    track = Track(parse_track_spec(doc, str(path), MIN_RADIUS))
    check_closure(track)
    x, y, heading = track.pieces[-1].pose(track.pieces[-1].length)
    assert math.hypot(x, y) < 1e-9 and abs(float(wrap(heading))) < 1e-9
    assert sum(p.curvature * p.length for p in track.pieces) == pytest.approx(2 * math.pi)
    # ... with its dip where we put it (so the overlap is the only fault).
    floor_y = track.pose_at(track.pieces[8].s0 + 1.0)[1]
    assert floor_y == pytest.approx(60.0 - depth)
    load_error(path, "overlaps itself")


def test_dip_layout_clear_of_the_road_loads(tmp_path):
    track = load_track(write(tmp_path, dip_layout(40.0)), MIN_RADIUS)
    assert track.length > 0


def test_figure_eight_is_rejected(tmp_path):
    # Two 270-degree loops of opposite hand joined by crossing diagonals: closes exactly.
    def arc(turn):
        return {turn: {"radius": 30.0, "angle_deg": 270.0}}

    diagonal = 60.0
    doc = {
        "name": "eight",
        "width": 7.0,
        "start": {"x": 0.0, "y": 0.0, "heading_deg": 45.0},
        "segments": [{"straight": diagonal}, arc("left"), {"straight": diagonal}, arc("right")],
    }
    path = write(tmp_path, doc)
    track = Track(parse_track_spec(doc, str(path), MIN_RADIUS))
    x, y, heading = track.pieces[-1].pose(track.pieces[-1].length)
    assert math.hypot(x, y) < 1e-9 and abs(float(wrap(heading - math.radians(45)))) < 1e-9
    load_error(path, "turns")


def test_invalid_yaml(tmp_path):
    path = write(tmp_path, "name: bad\nwidth: [7.0\nsegments:\n  - straight: 10\n")
    load_error(path, "not valid YAML")


def test_yaml_that_is_not_a_mapping(tmp_path):
    load_error(write(tmp_path, "- straight: 10\n"), "mapping")
    load_error(write(tmp_path, "", "empty.yaml"))


def test_unknown_track_name():
    message = load_error("no_such_track", "unknown track")
    for name in SHIPPED:
        assert name in message


def test_missing_path(tmp_path):
    missing = tmp_path / "nowhere" / "missing.yaml"
    load_error(missing, "not found")
    load_error(str(missing), "not found")


# ----------------------------------------------------------------------------- geometry

R = 50.0


@pytest.fixture(scope="module")
def circle(tmp_path_factory):
    path = write(tmp_path_factory.mktemp("circle"), circle_doc(radius=R))
    return load_track(path, MIN_RADIUS)


@pytest.fixture(scope="module")
def right_circle(tmp_path_factory):
    path = write(tmp_path_factory.mktemp("right"), circle_doc(radius=R, turn="right"))
    return load_track(path, MIN_RADIUS)


S_VALUES = np.linspace(0.0, 2 * math.pi * R, 37)[:-1] + 0.3


def test_circle_length_and_pieces(circle):
    assert circle.length == pytest.approx(2 * math.pi * R, rel=1e-12)
    assert len(circle.pieces) == 4
    assert circle.turn_mix() == pytest.approx(
        {"left_m": 2 * math.pi * R, "right_m": 0.0, "straight_m": 0.0}
    )


def test_circle_pose_heading_curvature(circle):
    """At 36 arc lengths round the circle (one test: the same invariant at every point)."""
    for s in S_VALUES:
        # Start (0, 0) heading east, turning left: the centre is (0, R).
        x, y, heading = circle.pose_at(s)
        theta = s / R
        assert (x, y) == pytest.approx((R * math.sin(theta), R - R * math.cos(theta)),
                                       abs=1e-9), s
        assert math.hypot(x, y - R) == pytest.approx(R, abs=1e-9), s
        assert float(wrap(heading - theta)) == pytest.approx(0.0, abs=1e-12), s
        assert float(wrap(circle.heading_at(s) - theta)) == pytest.approx(0.0, abs=1e-12), s
        # Heading is the tangent: perpendicular to the radius, counter-clockwise.
        tangent = np.array([math.cos(heading), math.sin(heading)])
        radial = np.array([x, y - R]) / R
        assert float(tangent @ radial) == pytest.approx(0.0, abs=1e-9), s
        assert radial[0] * tangent[1] - radial[1] * tangent[0] == pytest.approx(1.0), s
        assert circle.curvature_at(s) == pytest.approx(1.0 / R), s


def test_circle_wraps_and_vectorised_queries_agree(circle):
    s = np.array([-10.0, 0.0, 100.0, circle.length + 100.0, 3 * circle.length - 1.0])
    poses = circle.poses(s)
    for value, pose in zip(s, poses, strict=True):
        assert tuple(pose) == pytest.approx(circle.pose_at(float(value % circle.length)))
    np.testing.assert_allclose(circle.curvatures(s), 1.0 / R)
    assert circle.pose_at(circle.length + 100.0) == pytest.approx(circle.pose_at(100.0))


def test_circle_project(circle):
    """A point at radius R - d (inside the left turn for d > 0) has lateral +d: 12 arc
    lengths x 5 offsets, one test."""
    for s, d in itertools.product(S_VALUES[::3], (0.0, 1.0, 3.0, -1.0, -3.0)):
        theta = s / R
        x, y = (R - d) * math.sin(theta), R - (R - d) * math.cos(theta)
        s_found, lateral, piece = circle.project(x, y)
        assert lateral == pytest.approx(d, abs=1e-9)
        assert float(wrap((s_found - s) / R)) == pytest.approx(0.0, abs=1e-9)
        found = circle.pieces[piece]
        assert found.s0 <= s_found <= found.s0 + found.length
        # With a hint (the piece of the previous query, as the env gives it) the same answer; a
        # hint whose piece and neighbours do not cover the point falls back to all pieces.
        for hint in (piece, (piece - 1) % 4, (piece + 1) % 4, (piece + 2) % 4):
            s_hint, lateral_hint, piece_hint = circle.project(x, y, hint)
            assert lateral_hint == pytest.approx(d, abs=1e-9)
            assert float(wrap((s_hint - s) / R)) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("d", [2.0, -2.0])
def test_right_circle_project_sign(right_circle, d):
    """On a clockwise circle (centre (0, -R)), inside the turn is to the right: negative."""
    track = right_circle
    assert track.curvature_at(10.0) == pytest.approx(-1.0 / R)
    for s in S_VALUES[::4]:
        theta = s / R
        x, y, heading = track.pose_at(s)
        assert (x, y) == pytest.approx((R * math.sin(theta), -R + R * math.cos(theta)), abs=1e-9)
        assert float(wrap(heading + theta)) == pytest.approx(0.0, abs=1e-12)
        # Radius R + d: outside the right turn is to the left for d > 0.
        px, py = (R + d) * math.sin(theta), -R + (R + d) * math.cos(theta)
        s_found, lateral, _ = track.project(px, py)
        assert lateral == pytest.approx(d, abs=1e-9)
        assert float(wrap((s_found - s) / R)) == pytest.approx(0.0, abs=1e-9)


def test_project_on_a_straight_left_is_positive():
    track = load_track("train", MIN_RADIUS)  # starts at (0, 0) heading east along a straight
    s, lateral, piece = track.project(30.0, 2.0)
    assert (s, lateral, piece) == (pytest.approx(30.0), pytest.approx(2.0), 0)
    s, lateral, _ = track.project(30.0, -1.5, piece)
    assert (s, lateral) == (pytest.approx(30.0), pytest.approx(-1.5))


@pytest.mark.parametrize(
    ("segments", "count"),
    [([180.0, 180.0], 4), ([360.0], 4), ([270.0, 90.0], 4), ([150.0, 150.0, 60.0], 5)],
)
def test_long_arcs_are_split_into_pieces_of_at_most_90_degrees(tmp_path, segments, count):
    doc = circle_doc(radius=R)
    doc["segments"] = [{"left": {"radius": R, "angle_deg": a}} for a in segments]
    track = load_track(write(tmp_path, doc), MIN_RADIUS)
    assert len(track.pieces) == count
    for p in track.pieces:
        assert p.length / R <= math.pi / 2 + 1e-12
    assert track.length == pytest.approx(2 * math.pi * R)
    for s in S_VALUES[::5]:
        theta = s / R
        assert track.pose_at(s)[:2] == pytest.approx(
            (R * math.sin(theta), R - R * math.cos(theta)), abs=1e-9
        )
        # Projection stays right on arcs of 180 degrees and more.
        px, py = (R - 2) * math.sin(theta), R - (R - 2) * math.cos(theta)
        s_found, lateral, _ = track.project(px, py)
        assert lateral == pytest.approx(2.0, abs=1e-9)
        assert float(wrap((s_found - s) / R)) == pytest.approx(0.0, abs=1e-9)


def _lanes_agree_with_project(track: Track, laterals=(-3.0, -1.0, 0.0, 2.0, 3.3)):
    network = track.road_network()
    n = len(track.pieces)
    assert len(network.lanes_list()) == n
    # The lanes chain in driving order and each starts where the previous ends.
    for i in range(n):
        lane = network.get_lane(track.lane_index(i))
        following = network.get_lane(track.lane_index((i + 1) % n))
        assert lane.length == pytest.approx(track.pieces[i].length)
        # (the last lane ends where the loop closes, within the loader's closure tolerance)
        gap = np.linalg.norm(lane.position(lane.length, 0) - following.position(0, 0))
        assert gap < (CLOSURE_TOLERANCE_M if i == n - 1 else 1e-6)
    for s in np.linspace(0.0, track.length, 97)[:-1] + 0.7:
        x, y, heading = track.pose_at(s)
        for d in laterals:
            point = np.array([x - d * math.sin(heading), y + d * math.cos(heading)])
            s_found, lateral, piece = track.project(*point)
            assert lateral == pytest.approx(d, abs=1e-7)
            lane = network.get_lane(track.lane_index(piece))
            longitudinal, lane_lateral = lane.local_coordinates(point)
            assert lane_lateral == pytest.approx(lateral, abs=1e-7)
            assert track.pieces[piece].s0 + longitudinal == pytest.approx(s_found, abs=1e-6)
            np.testing.assert_allclose(lane.position(longitudinal, lane_lateral), point, atol=1e-6)
            assert float(wrap(lane.heading_at(longitudinal) - heading)) == pytest.approx(
                0.0, abs=1e-7
            )


def test_road_network_lanes_agree_with_project_on_the_circle(circle, right_circle):
    _lanes_agree_with_project(circle)
    _lanes_agree_with_project(right_circle)


def test_road_network_lanes_agree_with_project_on_180_degree_arcs(tmp_path):
    doc = circle_doc(radius=R, pieces=2, angle=180.0)
    _lanes_agree_with_project(load_track(write(tmp_path, doc), MIN_RADIUS))


@pytest.mark.parametrize("name", SHIPPED)
def test_road_network_lanes_agree_with_project_on_shipped_tracks(name):
    _lanes_agree_with_project(load_track(name, MIN_RADIUS))


def test_a_track_file_written_anew_is_read_anew_though_built_tracks_are_kept(tmp_path):
    """load_track keeps what it built (the overlap check is most of a preflight); a file
    written again at the same path, even with the same size, gives the new track."""
    path = write(tmp_path, circle_doc(width=7.0))
    first = load_track(path, MIN_RADIUS)
    assert load_track(path, MIN_RADIUS) is first
    write(tmp_path, circle_doc(width=8.0))  # same length of text: "7.0" -> "8.0"
    assert load_track(path, MIN_RADIUS).width == 8.0
    write(tmp_path, circle_doc(width=8.0, pieces=3))
    load_error(path, "does not close")  # and a bad file is refused again, never served from before
