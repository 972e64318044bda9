"""Samples and their labels: how a visited state becomes dataset rows.

A *sample* is one ROI image (59 x 255 x 3 uint8) with the past speed profile, its label (the
expert action, steering in alpha units and speed in m/s), the state's maneuver class (1..6,
labels.maneuver_class: the road's, the same for every camera), the camera it came from and
the track position (s, lateral). Every recorded state gives one sample per camera in
``data.cameras``; the side cameras' labels follow the paper's Eq. 3cam (see
:func:`camera_labels`). The label is always the clean expert action at the visited state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from sdagger_cli.config.schema import Config
from sdagger_cli.sim.env import TrackEnv
from sdagger_cli.sim.expert import Expert

CAMERA_NAMES = ("front", "left", "right")


# The paper writes Eq. 3cam in AirSim's convention (steering positive to the right): the left
# camera's label is the centre's + gamma, i.e. a correction to the right. Here left is positive,
# so the same correction is -offset for the left camera and +offset for the right one.
# The paper's steering offset is its camera angle gamma, in AirSim's normalised steering units.
# Ours are alpha units (heading change over l_ref = 1 m), where gamma would ask for a curvature
# of gamma per metre, far more than the expert's answer to a view yawed by gamma
# (k_heading * gamma). So the offset is its own setting, data.side_steering_offset_deg, with the
# default k_heading * camera.side_yaw_deg = 0.75 deg (tests/test_three_cameras.py derives it).
CAMERA_STEERING_SIGN = {"front": 0.0, "left": -1.0, "right": 1.0}


@dataclass
class Samples:
    """A batch of samples as parallel numpy arrays (row i of each is sample i)."""

    images: np.ndarray
    speeds: np.ndarray
    actions: np.ndarray
    classes: np.ndarray
    camera: np.ndarray
    s: np.ndarray
    lateral: np.ndarray

    def __len__(self) -> int:
        return len(self.actions)

    def take(self, index) -> Samples:
        return Samples(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    @staticmethod
    def concat(parts: list[Samples]) -> Samples:
        if len(parts) == 1:
            return parts[0]
        return Samples(
            **{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(Samples)}
        )

    @staticmethod
    def empty(roi_shape: tuple[int, int], history: int) -> Samples:
        return Samples(
            images=np.zeros((0, *roi_shape, 3), np.uint8),
            speeds=np.zeros((0, history), np.float32),
            actions=np.zeros((0, 2), np.float32),
            classes=np.zeros(0, np.int64),
            camera=np.zeros(0, np.int8),
            s=np.zeros(0, np.float32),
            lateral=np.zeros(0, np.float32),
        )


def profile_length(config: Config) -> int:
    """Columns of a sample's speed row: ``env.speed_history``, one more under the named variant
    ``model.wheel_angle_input`` (sim.env.TrackEnv.policy_profile)."""
    return config.env.speed_history + int(config.model.wheel_angle_input)


def camera_labels(action, cameras, offset: float, p_speed: float) -> np.ndarray:
    """Paper Eq. 3cam: (steering -/+ offset, speed - p_speed) for the left/right cameras.

    ``action`` is the centre label (steering, speed); ``offset`` is the steering offset in alpha
    units (rad; ``data.side_steering_offset_deg``, the paper's gamma). Returns
    (len(cameras), 2). Signs are for our left-positive steering (see CAMERA_STEERING_SIGN);
    speed labels are floored at 0.
    """
    steering, speed = float(action[0]), float(action[1])
    out = np.empty((len(cameras), 2), np.float32)
    for i, name in enumerate(cameras):
        sign = CAMERA_STEERING_SIGN[name]
        out[i, 0] = steering + sign * offset
        out[i, 1] = speed if name == "front" else max(0.0, speed - p_speed)
    return out


def expert_view_labels(env: TrackEnv, state, expert_action, cameras, gamma: float,
                       config: Config) -> np.ndarray:
    """Side-camera labels without Eq. 3cam's approximation: the expert's action at the pose
    the camera sees, the car yawed by the camera's true angle ``gamma`` (rad, camera.side_yaw_deg;
    left +gamma, right -gamma). Speed labels stay the expert's (no p_speed)."""
    expert = Expert(env.track, config.expert)
    out = np.empty((len(cameras), 2), np.float32)
    for i, name in enumerate(cameras):
        if name == "front":
            out[i] = expert_action
            continue
        yaw = -CAMERA_STEERING_SIGN[name] * gamma
        out[i] = expert.act(replace(state, heading=state.heading + yaw, course=state.course + yaw))
    return out


def record_state(env: TrackEnv, expert_action, config: Config, cameras=None) -> Samples:
    """Samples of the env's current state labelled by ``expert_action``, one per camera.

    This is how every algorithm adds a queried state to the dataset (cameras defaults to
    ``data.cameras``).
    """
    cameras = tuple(config.data.cameras if cameras is None else cameras)
    state = env.state
    if config.data.side_camera_labels == "expert":
        gamma = math.radians(config.camera.side_yaw_deg)
        labels = expert_view_labels(env, state, expert_action, cameras, gamma, config)
    else:
        offset = math.radians(config.data.side_steering_offset_deg)
        labels = camera_labels(expert_action, cameras, offset, config.data.p_speed)
    images = np.stack([env.render_roi(name) for name in cameras])
    speeds = env.policy_profile
    n = len(cameras)
    maneuver = Expert(env.track, config.expert).maneuver(state, config.labels)
    return Samples(
        images=images,
        speeds=np.repeat(speeds[None], n, axis=0),
        actions=labels,
        classes=np.full(n, maneuver, np.int64),
        camera=np.array([CAMERA_NAMES.index(c) for c in cameras], np.int8),
        s=np.full(n, state.s, np.float32),
        lateral=np.full(n, state.lateral, np.float32),
    )
