"""The simulated world's config groups: the vehicle, the cameras, the expert pi*, the labels
(Eq. multi-class's thresholds) and the environment (``conf/<group>/``), each field documented
where it is declared and range-checked by config.ranges. config.schema.Config holds them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from sdagger_cli.config.ranges import check_ranges, ranged, unique
from sdagger_cli.errors import UserInputError

CAMERAS = ("front", "left", "right")
"""The camera names (section Data Collection: a front camera, two side cameras)."""

MAX_FRAME_PIXELS = 1 << 22
"""A camera frame holds at most 4 Mi pixels: 12 MiB as height x width x 3 uint8 (the
paper's 256 x 144 is 36,864)."""

def cameras_subset(key: str, cameras, allow_empty: bool) -> None:
    unknown = set(cameras) - set(CAMERAS)
    if unknown or (not cameras and not allow_empty):
        raise UserInputError(f"config: {key} must be a {'' if allow_empty else 'non-empty '}"
                             f"subset of front, left, right, got {list(cameras)}")


@dataclass
class VehicleConfig:
    """highway-env's kinematic bicycle and our speed controller; steering is commanded in the
    paper's alpha units (sim.env)."""

    length_m: float = ranged(5.0, 0.5, 20.0)
    """m, in [0.5, 20]."""
    max_wheel_angle_deg: float = ranged(35.0, 0.0, 80.0, lo_open=True, hi_open=True)
    """In (0, 80); sets the minimum turning radius that track validation enforces."""
    max_accel: float = ranged(3.0, 0.0, 50.0, lo_open=True)
    """m/s^2, in (0, 50]: the speed controller's limits (with max_decel)."""
    max_decel: float = ranged(6.0, 0.0, 50.0, lo_open=True)
    """m/s^2, in (0, 50]."""
    speed_gain: float = ranged(1.5, 0.0, 100.0, lo_open=True)
    """1/s, in (0, 100]: acceleration = gain * (target speed - speed), clipped."""
    max_speed: float = ranged(30.0, 0.0, 100.0, lo_open=True)
    """m/s, in (0, 100]."""

    def validate(self) -> None:
        check_ranges("vehicle", self)


@dataclass
class CameraConfig:
    """The roof camera (and the paper's left/right cameras yawed by +-side_yaw_deg); frames are
    height x width x 3 uint8, at most MAX_FRAME_PIXELS pixels (12 MiB)."""

    width: int = ranged(256, 16, 4096)
    """Pixels, in [16, 4096]; width x height at most MAX_FRAME_PIXELS (4 Mi)."""
    height: int = ranged(144, 16, 4096)
    """Pixels, in [16, 4096]."""
    hfov_deg: float = ranged(90.0, 1.0, 170.0, hi_open=True)
    """Horizontal field of view, in [1, 170) degrees."""
    mount_height_m: float = ranged(1.5, 0.1, 10.0)
    """m above the ground, in [0.1, 10]."""
    pitch_deg: float = ranged(8.0, -80.0, 80.0)
    """Downward, in [-80, 80]; puts the horizon above the ROI (which must lie in the frame)."""
    side_yaw_deg: float = ranged(3.0, 0.0, 45.0)
    """gamma of the paper's Eq. 3cam, in [0, 45]."""
    texture_resolution_m: float = ranged(0.1, 0.01, 1.0)
    """Metres per pixel of the ground texture the cameras sample, in [0.01, 1]; a track's
    texture is also bounded (sim.camera.MAX_TEXTURE_PIXELS)."""
    roi_top: int = ranged(2, 0, 4096)
    """The ROI starts this many rows below the horizon, in [0, 4096]; the whole ROI must lie
    inside the frame (:meth:`roi_window`)."""
    roi_height: int = ranged(59, 1, 4096)
    """The paper's 59 x 255 region of interest; rows in [1, 4096]."""
    roi_width: int = ranged(255, 1, 4096)
    """Columns in [1, 4096], at most ``width``; centred."""

    def first_ground_row(self) -> int:
        """The first image row below the horizon of a pinhole camera pitched ``pitch_deg``
        down (square pixels, focal length from ``hfov_deg``)."""
        focal = (self.width / 2) / math.tan(math.radians(self.hfov_deg) / 2)
        horizon = (self.height - 1) / 2 - focal * math.tan(math.radians(self.pitch_deg))
        return int(math.floor(horizon)) + 1

    def roi_window(self) -> tuple[int, int, int, int]:
        """(top, bottom, left, right) of the ROI in frame pixels: ``roi_height`` rows from
        ``roi_top`` rows below the horizon, ``roi_width`` columns centred."""
        top = self.first_ground_row() + self.roi_top
        left = (self.width - self.roi_width) // 2
        return top, top + self.roi_height, left, left + self.roi_width

    def validate(self) -> None:
        check_ranges("camera", self)
        if self.width * self.height > MAX_FRAME_PIXELS:
            raise UserInputError(
                f"config: camera.width x camera.height ({self.width} x {self.height}) exceeds "
                f"{MAX_FRAME_PIXELS} pixels (a frame is at most 12 MiB)")
        if self.roi_width > self.width:
            raise UserInputError(f"config: camera.roi_width ({self.roi_width}) exceeds "
                                 f"camera.width ({self.width})")
        first = self.first_ground_row()
        top, bottom, _, _ = self.roi_window()
        if top < 0 or bottom > self.height:
            raise UserInputError(
                f"config: camera ROI rows [{top}, {bottom}) (camera.roi_top {self.roi_top} "
                f"rows below the horizon at row {first - 1}, camera.pitch_deg "
                f"{self.pitch_deg:g}) do not lie inside the {self.height}-row frame")


HEADING_FEEDBACKS = ("course", "body")
"""expert.heading_feedback's values (sim.expert.Expert)."""


@dataclass
class ExpertConfig:
    """The paper's rule-based expert (Eqs. SteeringCommand, RefDist, SpeedCommand) plus our
    feedback (README, "The expert")."""

    l_ref: float = ranged(1.0, 0.1, 100.0)
    """m, the look-ahead of alpha (Eq. RefDist), in [0.1, 100]."""
    k_steering: float = ranged(5.0, 0.0, 1000.0, lo_open=True)
    """In (0, 1000]."""
    v_cruise: float = ranged(13.8, 0.0, 100.0, lo_open=True)
    """m/s, V_cruise of Eq. SpeedCommand, in (0, 100]."""
    k_speed: float = ranged(10.0, 0.0, 1000.0)
    """In [0, 1000]."""
    v_min: float = ranged(3.0, 0.0, 100.0)
    """m/s, in [0, v_cruise]: floor on the speed command, so a sharp turn never asks to stop."""
    k_lateral: float = ranged(0.02, 0.0, 10.0)
    """Ours: rad of steering per metre of lateral offset, in [0, 10]."""
    k_heading: float = ranged(0.25, 0.0, 10.0)
    """Ours: rad of steering per rad of heading error, in [0, 10]."""
    heading_feedback: str = "course"
    """Ours: the heading whose error k_heading feeds back: ``course`` (the direction of
    travel, which holds the slip from the current wheel angle, i.e. from the previous executed
    steering command, hidden from the policy) or ``body`` (the car's heading, which the
    body-fixed camera sees), a named variant (an observable label, docs/protocol.md)."""

    def validate(self) -> None:
        check_ranges("expert", self)
        if self.heading_feedback not in HEADING_FEEDBACKS:
            raise UserInputError("config: expert.heading_feedback must be course or body, got "
                                 f"{self.heading_feedback!r}")
        if self.v_min > self.v_cruise:
            raise UserInputError("config: expert.v_min must not exceed expert.v_cruise")


@dataclass
class LabelsConfig:
    """Table "Threshold Values in Labeling Process" and the scale of the l2 metric (labels);
    every value in [0.001, 100] (degrees in [0.001, 90])."""

    tau_safe: float = ranged(0.5, 0.001, 100.0)
    tau_turn_deg: float = ranged(0.25, 0.001, 90.0)
    tau_speed_turn: float = ranged(10.0, 0.001, 100.0)
    tau_speed_straight: float = ranged(13.75, 0.001, 100.0)
    steering_deg_at_tau_safe: float = ranged(0.25, 0.001, 90.0)
    """The paper: tau_safe = 0.5 "yields 0.25 deg for the steering angle and 1 m/s for the
    speed difference"; each action error is scaled to make that hold."""
    speed_at_tau_safe: float = ranged(1.0, 0.001, 100.0)

    def validate(self) -> None:
        check_ranges("labels", self)


@dataclass
class EnvConfig:
    """The gymnasium env ``sdagger/Track-v0`` (sim.env)."""

    dt: float = ranged(0.1, 0.001, 1.0)
    """Seconds per env step (the policy runs at 10 Hz), in [0.001, 1]."""
    substeps: int = ranged(2, 1, 100)
    """highway-env Vehicle.step calls per env step, in [1, 100]."""
    max_seconds: float = ranged(1000.0, 0.0, 1e6, lo_open=True)
    """Truncation, in (0, 1e6] seconds."""
    speed_history: int = ranged(10, 1, 1000)
    """Length of the past speed profile in the observation, in [1, 1000]."""
    cameras: list[str] = field(default_factory=lambda: ["front"])
    """Rendered into the observation: any of front, left, right; [] for none."""
    start_speed: float = ranged(8.0, 0.0, 100.0)
    """m/s, in [0, 100]."""
    start_lateral_jitter_m: float = ranged(0.5, 0.0, 10.0)
    """m, in [0, 10]: reset() and restarts draw the start pose around the centreline."""
    start_heading_jitter_deg: float = ranged(3.0, 0.0, 90.0)
    """Degrees, in [0, 90]."""

    def validate(self) -> None:
        check_ranges("env", self)
        cameras_subset("env.cameras", self.cameras, allow_empty=True)
        unique("env.cameras", self.cameras)
        if self.max_seconds < self.dt:
            raise UserInputError(f"config: env.max_seconds ({self.max_seconds}) is below one "
                                 f"step (env.dt = {self.dt}): every episode would end before "
                                 "its first step")
