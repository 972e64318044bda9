"""``sdagger/Track-v0``: gymnasium's env checker, determinism, the expert's laps, termination
and truncation."""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

import sdagger_cli  # noqa: F401  (registers sdagger/Track-v0)
from sdagger_cli.config.load import load_config
from sdagger_cli.sim.env import TrackEnv, min_turn_radius
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.track_file import shipped_track_names

ENV_ID = "sdagger/Track-v0"
SHIPPED = shipped_track_names()  # every tracks/*.yaml: the paper's four and the stress suite
NO_CAMERAS = load_config(["env.cameras=[]"])

# gymnasium's checker recommends a symmetric, normalised Box action space. Ours is physical on
# purpose: (steering in the paper's alpha units [rad], target speed [m/s]) with asymmetric
# bounds [-max, max] x [0, max_speed]; the expert, the datasets and the paper's thresholds
# (0.25 deg, 10 m/s, 13.75 m/s) are all in these units. This is the one tolerated warning.
TOLERATED = "we recommend using a symmetric and normalized space"


@pytest.fixture(scope="module")
def env():
    made = gymnasium.make(ENV_ID, track="train")
    yield made.unwrapped
    made.close()


def test_make_gives_our_env(env):
    assert isinstance(env, TrackEnv)
    assert env.track.name == "train"
    assert set(env.observation_space.spaces) == {"front", "speeds"}
    assert env.observation_space["front"].shape == (144, 256, 3)
    assert env.observation_space["speeds"].shape == (load_config().env.speed_history,)


def test_check_env_passes(env):
    with pytest.warns(UserWarning, match=TOLERATED) as record:
        check_env(env)
    others = [str(w.message) for w in record if TOLERATED not in str(w.message)]
    assert not others, f"unexpected warnings from check_env: {others}"


def test_check_env_passes_without_cameras_and_with_all_three():
    for overrides in (["env.cameras=[]"], ["env.cameras=[front,left,right]"]):
        cfg = load_config(overrides)
        made = gymnasium.make(ENV_ID, track="test2", config=cfg)
        with pytest.warns(UserWarning, match=TOLERATED) as record:
            check_env(made.unwrapped)
        others = [str(w.message) for w in record if TOLERATED not in str(w.message)]
        assert not others, f"unexpected warnings from check_env: {others}"
        assert set(made.unwrapped.observation_space.spaces) == {*cfg.env.cameras, "speeds"}
        made.close()


def _rollout(env, seed, steps=50):
    obs, info = env.reset(seed=seed)
    expert = Expert(env.track, env.cfg.expert)
    observations, infos = [obs], [info]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(expert.act(env.state))
        observations.append(obs)
        infos.append({**info, "reward": reward, "terminated": terminated, "truncated": truncated})
    return observations, infos


def _assert_same(a, b):
    obs_a, infos_a = a
    obs_b, infos_b = b
    assert infos_a == infos_b  # exact float equality, bit for bit
    for x, y in zip(obs_a, obs_b, strict=True):
        assert x.keys() == y.keys()
        for key in x:
            assert x[key].dtype == y[key].dtype
            assert np.array_equal(x[key], y[key]), key


def test_reset_with_seed_is_reproducible_bit_for_bit(env):
    first = _rollout(env, seed=7)
    env.reset(seed=123)  # some unrelated history in between
    env.step(env.action_space.sample())
    _assert_same(first, _rollout(env, seed=7))
    # A fresh instance gives the same frames and states too.
    other = gymnasium.make(ENV_ID, track="train").unwrapped
    _assert_same(first, _rollout(other, seed=7))
    other.close()


def test_different_seeds_differ(env):
    obs1, info1 = env.reset(seed=1)
    obs2, info2 = env.reset(seed=2)
    assert info1["s"] != info2["s"]
    assert info1["lateral"] != info2["lateral"]
    assert not np.array_equal(obs1["front"], obs2["front"])


def test_reset_observation_is_in_the_space(env):
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert obs["front"].dtype == np.uint8
    np.testing.assert_array_equal(obs["speeds"], env.cfg.env.start_speed)
    assert info["laps"] == 0 and info["progress_m"] == 0.0 and info["time_s"] == 0.0


@pytest.mark.parametrize("name", SHIPPED)
def test_expert_drives_three_laps_from_20_random_starts(name):
    """Every shipped track, the stress suite (tracks/stress_*.yaml) included: a track the
    expert cannot lap is no test of a learned policy."""
    env = gymnasium.make(ENV_ID, track=name, config=NO_CAMERAS).unwrapped
    expert = Expert(env.track, env.cfg.expert)
    half_width = env.track.width / 2
    starts = set()
    for seed in range(20):
        _, info = env.reset(seed=seed)
        starts.add(round(info["s"], 3))
        worst = 0.0
        steps_limit = int(3.5 * env.track.length / env.cfg.expert.v_min / env.cfg.env.dt)
        for _ in range(steps_limit):
            _, _, terminated, truncated, info = env.step(expert.act(env.state))
            worst = max(worst, abs(info["lateral"]))
            assert not terminated, f"{name}, seed {seed}: left the road at s = {info['s']:.1f}"
            assert not truncated
            if info["laps"] >= 3:
                break
        assert info["laps"] == 3, f"{name}, seed {seed}: only {info['progress_m']:.0f} m"
        assert worst < half_width
    assert len(starts) == 20  # 20 different start positions


def test_leaving_the_road_terminates():
    for sign in (1.0, -1.0):  # steer hard left, then hard right
        env = TrackEnv("train", NO_CAMERAS)
        env.reset(seed=0, options={"s": 20.0})  # on the first, long straight
        assert abs(env.vehicle.lateral) <= env.cfg.env.start_lateral_jitter_m
        action = np.array([sign * env.max_steering, 10.0], np.float32)
        previous = None
        for _ in range(100):
            _, _, terminated, truncated, info = env.step(action)
            if terminated:
                break
            previous = info
        assert terminated and not truncated
        assert sign * info["lateral"] > env.track.width / 2  # left is positive
        assert previous is not None and abs(previous["lateral"]) <= env.track.width / 2


def test_truncation_after_max_seconds():
    cfg = load_config(["env.cameras=[]", "env.max_seconds=2"])
    env = TrackEnv("train", cfg)
    expert = Expert(env.track, cfg.expert)
    env.reset(seed=0)
    steps = round(cfg.env.max_seconds / cfg.env.dt)
    for step in range(1, steps + 1):
        _, _, terminated, truncated, info = env.step(expert.act(env.state))
        assert not terminated
        assert truncated == (step == steps), step
    assert info["time_s"] == pytest.approx(2.0)


def test_min_turn_radius_matches_highway_env_kinematics():
    """Drive highway-env's Vehicle at full lock and measure the circle it draws."""
    cfg = load_config().vehicle
    network = RoadNetwork()  # highway-env's Vehicle needs some lane to look up
    network.add_lane("a", "b", StraightLane((-100.0, 0.0), (100.0, 0.0)))
    road = Road(network=network)
    vehicle = Vehicle(road, np.array([0.0, 0.0]), 0.0, 5.0)
    vehicle.MAX_SPEED = 5.0
    vehicle.action = {"steering": math.radians(cfg.max_wheel_angle_deg), "acceleration": 0.0}
    points = []
    for _ in range(2000):  # 20 s at 5 m/s: more than one full circle
        vehicle.step(0.01)
        points.append(vehicle.position.copy())
    points = np.array(points)
    centre = (points.max(axis=0) + points.min(axis=0)) / 2
    radii = np.linalg.norm(points - centre, axis=1)
    expected = min_turn_radius(cfg.length_m, cfg.max_wheel_angle_deg)
    assert Vehicle.LENGTH == cfg.length_m
    np.testing.assert_allclose(radii, expected, rtol=2e-3)


def test_steering_is_in_alpha_units():
    """A constant command alpha drives the curvature alpha / l_ref (left positive)."""
    cfg = load_config(["env.cameras=[]"])
    env = TrackEnv("train", cfg)
    env.reset(seed=0, options={"s": 5.0})
    alpha = 0.02  # 50 m radius for l_ref = 1 m
    headings = []
    positions = []
    for _ in range(30):
        env.step(np.array([alpha, cfg.env.start_speed], np.float32))
        headings.append(env.state.course)
        positions.append(env.vehicle.position.copy())
    # Course change per metre travelled, over the last 20 steps (steady state).
    turned = headings[-1] - headings[9]
    travelled = np.sum(np.linalg.norm(np.diff(np.array(positions[9:]), axis=0), axis=1))
    assert turned / travelled == pytest.approx(alpha / cfg.expert.l_ref, rel=0.02)


# ------------------------------------------------------------------------------ the fleet


def test_fleet_places_in_order_batches_and_restarts_a_car_that_leaves_the_road():
    from sdagger_cli.sim.fleet import Fleet

    config = load_config(["experiment=smoke"])
    fleet = Fleet.on_track("train", config, 3, np.random.default_rng(4))
    assert len({car.rig for car in fleet.cars}) == 1  # one shared ground texture
    replay = np.random.default_rng(4)  # the same draws, car 0 first
    for car in fleet.cars:
        twin = TrackEnv(fleet.track, NO_CAMERAS)
        twin.place_at_random(replay, config.env.start_speed)
        assert (car.state.x, car.state.y) == (twin.state.x, twin.state.y)
    frames, speeds = fleet.observe(2)
    assert frames.shape == (2, 59, 255, 3) and frames.dtype == np.uint8
    assert speeds.shape == (2, config.env.speed_history)
    assert list(fleet.batches(8)) == [3, 3, 2] and list(fleet.batches(0)) == []
    hard_left = (fleet.cars[0].max_steering, 10.0)
    left_road = [fleet.step(0, hard_left)[1] for _ in range(200)]
    assert any(left_road) and not fleet.cars[0].off_road  # restarted on the spot
    fixed = Fleet(fleet.cars[1:2], restart_off_road=False)
    left_road = [fixed.step(0, hard_left)[1] for _ in range(200)]
    assert left_road[-1] and fixed.cars[0].off_road  # not restarted: the client decides
