"""D0 collection: the expert drives, its executed action perturbed (ours), and every
``data.record_every``-th state is recorded with the clean expert label (data.samples).

The expert drives with small AR(1) perturbations added to the *executed* action
(``data.steering_noise``, ``data.speed_noise``, ``data.noise_rho``) and rollouts restart at a
random pose every ``data.episode_steps`` steps or on leaving the road, so the data holds the
off-centre states a learned policy visits and recovers from. D0 holds ``data.d0_samples``
samples, as the paper's 2800 images.
"""

from __future__ import annotations

import math

import numpy as np

from sdagger_cli.config.schema import Config
from sdagger_cli.data.samples import Samples, record_state
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert
from sdagger_cli.sim.fleet import Fleet, make_env


def collect_expert_data(
    config: Config,
    n_samples: int,
    rng: np.random.Generator,
    track="train",
    env: TrackEnv | None = None,
    expert: Expert | None = None,
) -> Samples:
    """Expert-driven samples with perturbed execution (module docstring); exactly n_samples.
    One car (``env``, else a new one on ``track``) and ``expert`` (else the
    paper's on the car's track); a due restart waits for the next step, so
    the rng is never drawn after the last sample."""
    data = config.data
    fleet = Fleet([env or make_env(track, config)], rng,
                  lambda rng: float(rng.uniform(data.start_speed_min, data.start_speed_max)),
                  restart_off_road=False)
    car = fleet.cars[0]
    expert = expert or Expert(car.track, config.expert)
    parts: list[Samples] = []
    count = 0
    sigma = np.array([data.steering_noise, data.speed_noise])
    scale = sigma * math.sqrt(1 - data.noise_rho**2)
    steps = data.episode_steps
    while count < n_samples:
        if steps >= data.episode_steps or car.off_road:
            fleet.restart(0)
            noise, steps = rng.normal(size=2) * sigma, 0
        action = expert.act(car.state)
        if steps % data.record_every == 0:
            parts.append(record_state(car, action, config))
            count += len(parts[-1])
        noise = data.noise_rho * noise + scale * rng.normal(size=2)
        fleet.step(0, np.add(action, noise))
        steps += 1
    return Samples.concat(parts).take(slice(0, n_samples))
