"""`sdagger bench`: our env and camera against highway-env's own racetrack-v0, in one run."""

from __future__ import annotations

import copy
import os
import time
import warnings

import numpy as np

from sdagger_cli.config.schema import Config


def _rate(work, seconds: float) -> float:
    """Calls of ``work`` per second, timed for at least ``seconds`` (after one warm-up call)."""
    work()
    count, start = 0, time.perf_counter()
    while True:
        work()
        count += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return count / elapsed


def bench_env(config: Config, track: str, seconds: float) -> float:
    """env.step calls per second of sdagger/Track-v0 with no cameras, driven by the expert."""
    import gymnasium as gym

    import sdagger_cli  # noqa: F401  (registers the env)
    from sdagger_cli.sim.expert import Expert

    config = copy.deepcopy(config)
    config.env.cameras = []
    env = gym.make("sdagger/Track-v0", track=track, config=config)
    inner = env.unwrapped
    env.reset(seed=0)
    expert = Expert(inner.track, config.expert)
    actions = []
    for _ in range(2000):
        action = np.asarray(expert.act(inner.state), np.float32)
        actions.append(action)
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    env.reset(seed=0)
    cursor = [0]

    def step():
        action = actions[cursor[0] % len(actions)]
        cursor[0] += 1
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    return _rate(step, seconds)


def bench_camera(config: Config, track: str, seconds: float) -> float:
    from sdagger_cli.sim.camera import CameraRig
    from sdagger_cli.sim.env import load_track_for

    loaded = load_track_for(track, config.vehicle)
    rig = CameraRig(loaded, config.camera)
    poses = loaded.poses(np.linspace(0, loaded.length, 997, endpoint=False))
    cursor = [0]

    def render():
        x, y, heading = poses[cursor[0] % len(poses)]
        cursor[0] += 1
        rig.render(float(x), float(y), float(heading))

    return _rate(render, seconds)


def bench_racetrack(seconds: float) -> tuple[float, float]:
    """highway-env's racetrack-v0: env.step with ContinuousAction and no rendering, and its
    pygame top-down render at 256x144. Its deprecation and env-checker warnings are silenced."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _bench_racetrack(seconds)


def _bench_racetrack(seconds: float) -> tuple[float, float]:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    import gymnasium as gym
    import highway_env  # noqa: F401

    env = gym.make("racetrack-v0", config={"action": {"type": "ContinuousAction"}})
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, np.float32)

    def step():
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    steps_per_s = _rate(step, seconds)
    view = gym.make(
        "racetrack-v0",
        render_mode="rgb_array",
        config={"action": {"type": "ContinuousAction"}, "screen_width": 256, "screen_height": 144},
    )
    view.reset(seed=0)
    frame = view.render()
    assert frame.shape[:2] == (144, 256), frame.shape
    render_fps = _rate(view.render, seconds)
    env.close()
    view.close()
    return steps_per_s, render_fps


def run_bench(
    config: Config, track: str = "train", seconds: float = 3.0, progress: bool = True
) -> dict[str, float]:
    """All benchmark figures, measured in this one process, one after another."""
    import torch

    from sdagger_cli.progress import progress_bar

    torch.set_num_threads(1)
    stages = progress_bar(total=3, desc="bench", disable=not progress)
    env_rate = bench_env(config, track, seconds)
    stages.update()
    camera_fps = bench_camera(config, track, seconds)
    stages.update()
    racetrack_rate, topdown_fps = bench_racetrack(seconds)
    stages.update()
    stages.close()
    result = {
        "env_steps_per_s": round(env_rate, 1),
        "camera_fps": round(camera_fps, 1),
        "racetrack_v0_steps_per_s": round(racetrack_rate, 1),
        "pygame_topdown_fps": round(topdown_fps, 1),
    }
    result["env_speedup_vs_racetrack_v0"] = round(env_rate / racetrack_rate, 1)
    result["camera_speedup_vs_pygame_topdown"] = round(camera_fps / topdown_fps, 1)
    return result
