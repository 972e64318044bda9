"""Closed-loop driving: run a policy on a track, summarise it, optionally record a video."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from sdagger_cli.errors import UserInputError
from sdagger_cli.progress import progress_bar
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import Fleet

if TYPE_CHECKING:
    from sdagger_cli.learning.policy import Learner


class DrivingPolicy(Protocol):
    """Anything that picks (steering, target speed) for each car of a fleet: (B, 2)."""

    def act(self, fleet: Fleet) -> np.ndarray: ...


class ExpertPolicy:
    """pi*, driving from the privileged car state."""

    def __init__(self, env: TrackEnv):
        self.expert = Expert(env.track, env.cfg.expert)

    def act(self, fleet: Fleet) -> np.ndarray:
        return np.array([self.expert.act(car.state) for car in fleet.cars], np.float64)


class LearnedDriver:
    """A learner (Policy or EnsemblePolicy) driving from the fleet's observations."""

    def __init__(self, policy: Learner):
        self.policy = policy

    def act(self, fleet: Fleet) -> np.ndarray:
        return fleet.act(self.policy).actions


def check_policy_name(name: str) -> None:
    """``--policy``: 'expert' or an existing checkpoint or run folder, else one line."""
    if name != "expert" and not Path(name).exists():
        raise UserInputError(
            f"--policy {name}: no such file or folder; give 'expert', a checkpoint (.pt) or a "
            "run's iter_*/best folder"
        )


def driver_for(name: str, env: TrackEnv) -> DrivingPolicy:
    """The driver ``--policy`` names: the expert, or a checkpoint loaded and checked against
    the track's config before driving starts."""
    from sdagger_cli.learning.checkpoint import load_learner

    check_policy_name(name)
    if name == "expert":
        return ExpertPolicy(env)
    return LearnedDriver(load_learner(Path(name), env.cfg))


@dataclass
class DriveSummary:
    distance_m: float
    laps: int
    offroad_events: int
    mean_abs_lateral_m: float
    seconds: float

    def to_dict(self) -> dict:
        return asdict(self)


def drive(
    env: TrackEnv,
    policy: DrivingPolicy,
    seconds: float,
    seed: int = 0,
    video_path: Path | None = None,
    progress: bool = True,
) -> DriveSummary:
    """Drive for ``seconds`` of simulated time (a fleet of one, ``env``). Leaving the road counts
    an off-road event; then, or after ``env.max_seconds``, the env is reset at a random position
    (seeded from its own rng, as gymnasium's reset). Laps count whole laps of progress."""
    steps = max(1, int(round(seconds / env.cfg.env.dt)))
    env.reset(seed=seed)
    fleet = Fleet([env], restart_off_road=False)
    recorder = VideoRecorder(env, video_path) if video_path else None
    distance = 0.0
    progress_m = 0.0
    offroad = 0
    abs_lateral = 0.0
    try:
        for _ in progress_bar(range(steps), desc=f"driving {env.track.name}", disable=not progress):
            action = policy.act(fleet)[0]
            ds, left_road = fleet.step(0, np.asarray(action, np.float32))
            distance += abs(ds)
            progress_m += ds
            abs_lateral += abs(env.state.lateral)
            if recorder:
                recorder.add(action, offroad)
            if left_road or env.time >= env.cfg.env.max_seconds - 1e-9:
                offroad += int(left_road)
                env.reset(seed=int(env.np_random.integers(2**31)))
    finally:
        if recorder:
            recorder.close()
    return DriveSummary(
        distance_m=round(distance, 3),
        laps=int(math.floor(progress_m / env.track.length)),
        offroad_events=offroad,
        mean_abs_lateral_m=round(abs_lateral / steps, 4),
        seconds=round(steps * env.cfg.env.dt, 3),
    )


class VideoRecorder:
    """An H.264 mp4 of the front camera beside a top-down map of the track."""

    def __init__(self, env: TrackEnv, path: Path):
        import imageio.v2 as imageio

        from sdagger_cli.tools.viz import TrackMap

        self.env = env
        self.path = Path(path)
        self.map = TrackMap(env, size=288)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        fps = int(round(1.0 / env.cfg.env.dt))
        self.writer = imageio.get_writer(
            self.tmp, fps=fps, codec="libx264", quality=7, macro_block_size=16,
            ffmpeg_log_level="error", pixelformat="yuv420p",
        )
        self.ok = False

    def add(self, action, offroad_events: int) -> None:
        from sdagger_cli.tools.viz import compose_video_frame

        self.writer.append_data(compose_video_frame(self.env, self.map, action, offroad_events))

    def close(self) -> None:
        import os

        self.writer.close()
        os.replace(self.tmp, self.path)
