"""``sdagger/Track-v0``: a gymnasium env on highway-env's kinematic Vehicle and our tracks.

Action: (steering, target speed). Steering is in the paper's alpha units (heading change over
``expert.l_ref`` metres, left positive, see expert.py): the env turns it into the front-wheel
angle that drives that curvature in highway-env's bicycle model. A speed controller turns the
target speed into acceleration, as in the paper (no throttle or brake).

Observation: a Dict of camera frames (``env.cameras``: front, left, right; uint8 144x256x3) and
``speeds``, the past speed profile (oldest first). The episode terminates when the car's centre
leaves the road and truncates after ``env.max_seconds``.
"""

from __future__ import annotations

import math
from collections import deque

import gymnasium as gym
import numpy as np
from highway_env.road.road import Road
from highway_env.vehicle.kinematics import Vehicle

from sdagger_cli.config.schema import Config
from sdagger_cli.config.world import VehicleConfig
from sdagger_cli.sim.camera import CameraRig
from sdagger_cli.sim.expert import CarState, wrap_angle
from sdagger_cli.sim.track import Track
from sdagger_cli.sim.track_file import load_track


def min_turn_radius(length_m: float, max_wheel_angle_deg: float) -> float:
    """Tightest circle the bicycle model can drive: R = (L/2) / sin(atan(tan(delta)/2))."""
    slip = math.atan(math.tan(math.radians(max_wheel_angle_deg)) / 2)
    return (length_m / 2) / math.sin(slip)


def load_track_for(track: str, vehicle: VehicleConfig) -> Track:
    """Load a track, rejecting radii this vehicle cannot turn."""
    return load_track(track, min_turn_radius(vehicle.length_m, vehicle.max_wheel_angle_deg))


def tracking_error(state: CarState, track: Track) -> tuple[float, float]:
    """(lateral offset m, course error rad) of a car, signed as in sim/track.py: what an expert
    watching it sees."""
    return state.lateral, wrap_angle(state.course - track.heading_at(state.s))


def edge_margin(state: CarState, track: Track) -> tuple[float, float]:
    """(distance m from a car's centre to the nearer road edge, seconds until its course
    reaches the edge it is heading for at its current speed; inf when it runs parallel). The
    car is off the road (:attr:`TrackEnv.off_road`) when the first is negative."""
    half = track.width / 2
    course = wrap_angle(state.course - track.heading_at(state.s))
    drift = state.speed * math.sin(course)  # m/s, positive to the left (lateral's sign)
    ahead = half - state.lateral if drift > 0 else half + state.lateral
    seconds = ahead / abs(drift) if drift != 0 else math.inf
    return half - abs(state.lateral), max(seconds, 0.0)


def wheel_angle_for_curvature(curvature: float, length_m: float) -> float:
    """Front-wheel angle whose steady turn has this curvature in highway-env's Vehicle.step."""
    sin_slip = max(-0.999, min(0.999, curvature * length_m / 2))
    return math.atan(2 * math.tan(math.asin(sin_slip)))


class TrackVehicle(Vehicle):
    """highway-env's kinematic Vehicle with a local lane search.

    highway-env's ``on_state_update`` scans every lane of the network at every step for the
    closest one; here only the current piece and its neighbours are searched.
    """

    MIN_SPEED = 0.0

    def __init__(self, road: Road, track: Track, x: float, y: float, heading: float, speed: float):
        self.track = track
        self.s, self.lateral, self.piece = track.project(x, y)
        super().__init__(road, np.array([x, y], dtype=np.float64), heading, speed)

    def on_state_update(self) -> None:
        self.s, self.lateral, self.piece = self.track.project(
            float(self.position[0]), float(self.position[1]), self.piece
        )
        self.lane_index = self.track.lane_index(self.piece)
        self.lane = self.road.network.get_lane(self.lane_index)


class TrackEnv(gym.Env):
    """Drive a closed track from camera frames and the past speed profile."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        track: str | Track = "train",
        config: Config | None = None,
        render_mode: str | None = None,
    ):
        self.cfg = (config or Config()).validate()
        vehicle = self.cfg.vehicle
        self.min_radius = min_turn_radius(vehicle.length_m, vehicle.max_wheel_angle_deg)
        self.track = track if isinstance(track, Track) else load_track_for(track, vehicle)
        self.road = Road(network=self.track.road_network(), np_random=np.random.RandomState(0))
        self.cameras = tuple(self.cfg.env.cameras)
        self.rig = CameraRig(self.track, self.cfg.camera) if self.cameras else None
        self.render_mode = render_mode
        self.max_steering = self.cfg.expert.l_ref / self.min_radius
        self.action_space = gym.spaces.Box(
            low=np.array([-self.max_steering, 0.0], np.float32),
            high=np.array([self.max_steering, vehicle.max_speed], np.float32),
            dtype=np.float32,
        )
        cam = self.cfg.camera
        spaces = {
            name: gym.spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8)
            for name in self.cameras
        }
        spaces["speeds"] = gym.spaces.Box(
            0.0, vehicle.max_speed, (self.cfg.env.speed_history,), np.float32
        )
        self.observation_space = gym.spaces.Dict(spaces)
        self.vehicle: TrackVehicle | None = None
        self._speeds: deque[float] = deque(maxlen=self.cfg.env.speed_history)
        self.time = 0.0
        self.progress = 0.0

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> CarState:
        v = self.vehicle
        assert v is not None, "call reset() first"
        heading = float(v.heading)
        slip = math.atan(0.5 * math.tan(float(v.action["steering"])))
        return CarState(
            float(v.position[0]), float(v.position[1]), heading, float(v.speed),
            v.s, v.lateral, heading + slip,
        )

    @property
    def speed_profile(self) -> np.ndarray:
        """The past speed profile of the observation (oldest first), float32."""
        return np.asarray(self._speeds, dtype=np.float32)

    @property
    def executed_steering(self) -> float:
        """The previous executed steering command (alpha units, after clipping), recovered
        from the current wheel angle (the inverse of :func:`wheel_angle_for_curvature`); 0
        after :meth:`place`."""
        v = self.vehicle
        assert v is not None, "call reset() first"
        slip = math.atan(0.5 * math.tan(float(v.action["steering"])))
        return 2 * math.sin(slip) / self.cfg.vehicle.length_m * self.cfg.expert.l_ref

    @property
    def policy_profile(self) -> np.ndarray:
        """The policy's non-image input, float32: the speed profile, and under the named
        variant ``model.wheel_angle_input`` the :attr:`executed_steering` appended as its last
        column (a named variant)."""
        if not self.cfg.model.wheel_angle_input:
            return self.speed_profile
        return np.append(self.speed_profile, np.float32(self.executed_steering))

    @property
    def laps(self) -> int:
        return int(math.floor(self.progress / self.track.length))

    def place(self, s: float, lateral: float, heading_offset: float, speed: float) -> None:
        """Put the car at arc length s with the given offsets; clears the speed history."""
        x, y, road_heading = self.track.pose_at(s)
        x -= lateral * math.sin(road_heading)
        y += lateral * math.cos(road_heading)
        heading = road_heading + heading_offset
        self.vehicle = TrackVehicle(self.road, self.track, x, y, heading, speed)
        self.road.vehicles = [self.vehicle]
        self._speeds.clear()
        self._speeds.extend([speed] * self._speeds.maxlen)

    def place_at_random(self, rng: np.random.Generator, speed: float,
                        s: float | None = None) -> None:
        """A uniform arc length (unless ``s`` is given) with the start jitter of ``env``."""
        env = self.cfg.env
        s = float(s) if s is not None else float(rng.uniform(0, self.track.length))
        lateral = float(rng.uniform(-1, 1)) * env.start_lateral_jitter_m
        heading = math.radians(float(rng.uniform(-1, 1)) * env.start_heading_jitter_deg)
        self.place(s, lateral, heading, speed)

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        self.place_at_random(self.np_random, self.cfg.env.start_speed, options.get("s"))
        self.time = 0.0
        self.progress = 0.0
        return self._observation(), self._info()

    def step(self, action):
        assert self.vehicle is not None, "call reset() before step()"
        steering, target_speed = float(action[0]), float(action[1])
        steering = max(-self.max_steering, min(self.max_steering, steering))
        vehicle_cfg = self.cfg.vehicle
        target_speed = max(0.0, min(vehicle_cfg.max_speed, target_speed))
        wheel = wheel_angle_for_curvature(steering / self.cfg.expert.l_ref, vehicle_cfg.length_m)
        dt = self.cfg.env.dt / self.cfg.env.substeps
        v = self.vehicle
        s_before = v.s
        for _ in range(self.cfg.env.substeps):
            accel = vehicle_cfg.speed_gain * (target_speed - v.speed)
            accel = max(-vehicle_cfg.max_decel, min(vehicle_cfg.max_accel, accel))
            v.action = {"steering": wheel, "acceleration": accel}
            v.step(dt)
        v.speed = max(0.0, min(vehicle_cfg.max_speed, float(v.speed)))
        ds = (v.s - s_before + self.track.length / 2) % self.track.length - self.track.length / 2
        self.progress += ds
        self.time += self.cfg.env.dt
        self._speeds.append(v.speed)
        terminated = self.off_road
        truncated = self.time >= self.cfg.env.max_seconds - 1e-9
        return self._observation(), float(ds), terminated, truncated, self._info()

    @property
    def off_road(self) -> bool:
        assert self.vehicle is not None
        return abs(self.vehicle.lateral) > self.track.width / 2

    def tracking_error(self) -> tuple[float, float]:
        """:func:`tracking_error` of the car."""
        return tracking_error(self.state, self.track)

    def edge_margin(self) -> tuple[float, float]:
        """:func:`edge_margin` of the car."""
        return edge_margin(self.state, self.track)

    def render_camera(self, camera: str = "front") -> np.ndarray:
        return self._rig().render(*self._pose(), camera)

    def render_roi(self, camera: str = "front") -> np.ndarray:
        """The 59 x 255 ROI of ``camera`` alone (CameraRig.render_roi)."""
        return self._rig().render_roi(*self._pose(), camera)

    def _rig(self) -> CameraRig:
        self.rig = self.rig or CameraRig(self.track, self.cfg.camera)
        return self.rig

    def _pose(self) -> tuple[float, float, float]:
        v = self.vehicle
        assert v is not None, "call reset() first"
        return float(v.position[0]), float(v.position[1]), float(v.heading)

    def render(self):
        if self.render_mode == "rgb_array":
            return self.render_camera("front")
        return None

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {name: self.render_camera(name) for name in self.cameras}
        obs["speeds"] = np.asarray(self._speeds, dtype=np.float32)
        return obs

    def _info(self) -> dict:
        v = self.vehicle
        assert v is not None
        road_heading = self.track.heading_at(v.s)
        return {
            "s": v.s,
            "lateral": v.lateral,
            "heading_error": wrap_angle(float(v.heading) - road_heading),
            "speed": float(v.speed),
            "progress_m": self.progress,
            "laps": self.laps,
            "time_s": self.time,
        }
