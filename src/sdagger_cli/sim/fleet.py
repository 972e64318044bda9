"""A fleet: N cars on one track in lockstep, the loop every rollout shares.

Conventions (every client relies on them, and on the random draws they fix):
- Car k is ``cars[k]``; a round moves the first ``count`` cars, in order k = 0, 1, ...
  (:meth:`Fleet.batches` gives each round's count, fewer in the last).
- :meth:`Fleet.observe` gives what a learner sees: front ROIs (B, 59, 255, 3) uint8 and the past
  speed profiles (B, H) float32; :meth:`Fleet.act` hands them to ``policy.act`` in one batch.
  Actions are numpy (steering in alpha units, target speed in m/s); a policy is any object with
  ``act(frames, speeds)`` (this package never imports learning/ nor torch).
- A restart puts a car at a random pose: ``place_at_random(rng, speed)``, ``speed`` being
  ``start_speed`` or, when that is a callable, ``start_speed(rng)`` drawn first. :meth:`Fleet.step`
  restarts a car that leaves the road at once, before the next car moves, unless the fleet was
  made with ``restart_off_road=False`` (then the client restarts it, or not).
- :meth:`Fleet.on_track` places its cars at random in order, car 0 first.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace

import numpy as np

from sdagger_cli.config.schema import Config
from sdagger_cli.sim.camera import CameraRig
from sdagger_cli.sim.env import TrackEnv

StartSpeed = float | Callable[[np.random.Generator], float]


def make_env(track, config: Config, like: TrackEnv | None = None) -> TrackEnv:
    """A TrackEnv that renders only on request (``render_roi``): collection, evaluation.

    ``like``: share that env's track and camera rig (no second ground texture).
    """
    quiet = replace(config, env=replace(config.env, cameras=[]))
    env = TrackEnv(like.track if like else track, quiet)
    if like is not None:
        env.rig = like.rig or CameraRig(like.track, config.camera)
        like.rig = env.rig
    return env


class Fleet:
    """Cars driving side by side (module docstring); a single-car loop is a fleet of one."""

    def __init__(self, cars: list[TrackEnv], rng: np.random.Generator | None = None,
                 start_speed: StartSpeed = 0.0, restart_off_road: bool = True):
        self.cars = list(cars)
        self.rng = rng
        self.start_speed = start_speed
        self.restart_off_road = restart_off_road

    @classmethod
    def on_track(cls, track, config: Config, n: int, rng: np.random.Generator,
                 first: TrackEnv | None = None, start_speed: StartSpeed | None = None) -> Fleet:
        """``n`` cars: ``first`` (else a new quiet env on ``track``) and ``n - 1`` more sharing
        its track and rig, each placed at random; ``start_speed`` defaults to
        ``env.start_speed``."""
        first = first or make_env(track, config)
        cars = [first] + [make_env(first.track, config, like=first) for _ in range(n - 1)]
        speed = config.env.start_speed if start_speed is None else start_speed
        fleet = cls(cars, rng, speed)
        for k in range(n):
            fleet.restart(k)
        return fleet

    def __len__(self) -> int:
        return len(self.cars)

    @property
    def track(self):
        return self.cars[0].track

    def restart(self, k: int) -> None:
        """Car ``k`` at a random pose and start speed (the fleet's rng)."""
        speed = self.start_speed(self.rng) if callable(self.start_speed) else self.start_speed
        self.cars[k].place_at_random(self.rng, speed)

    def observe(self, count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(front ROIs (B, 59, 255, 3) uint8, speed profiles (B, H); TrackEnv.policy_profile)
        of the first ``count``."""
        cars = self.cars[:count]
        return (np.stack([car.render_roi("front") for car in cars]),
                np.stack([car.policy_profile for car in cars]))

    def act(self, policy, count: int | None = None):
        """``policy.act`` on the first ``count`` cars' observations, one batch."""
        return policy.act(*self.observe(count))

    def step(self, k: int, action) -> tuple[float, bool]:
        """Car ``k`` executes ``action``: (progress along the road in m, whether it left the
        road); a car that left is restarted unless ``restart_off_road`` is off."""
        car = self.cars[k]
        _, ds, _, _, _ = car.step(action)
        left_road = car.off_road
        if left_road and self.restart_off_road:
            self.restart(k)
        return ds, left_road

    def batches(self, total: int) -> Iterator[int]:
        """How many cars move in each round until ``total`` car-steps are done."""
        done = 0
        while done < total:
            count = min(len(self.cars), total - done)
            yield count
            done += count
