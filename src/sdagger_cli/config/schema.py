"""Typed configuration: one dataclass per Hydra config group (``conf/<group>/``), each with
its fields documented where they are declared and a ``validate()`` for the ranges that types
cannot express; :meth:`Config.validate` runs them all, then the checks that span groups.

Only config.load turns YAML into these dataclasses; the rest of the code only sees them. Every
failure is one UserInputError line naming the field.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from sdagger_cli.errors import UserInputError

CAMERAS = ("front", "left", "right")
PROTOCOLS = ("paper", "calibrated")
PRECISIONS = ("fp32", "bf16", "auto")
"""``train.precision``'s values (learning.precision)."""


def _check(group: str, obj, test, words: str, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        ok = isinstance(value, int | float) and math.isfinite(value) and test(value)
        if not ok:
            raise UserInputError(f"config: {group}.{name} must be {words}, got {value!r}")


def positive(group: str, obj, *names: str) -> None:
    """Each field is a finite number > 0."""
    _check(group, obj, lambda v: v > 0, "a positive number", names)


def non_negative(group: str, obj, *names: str) -> None:
    _check(group, obj, lambda v: v >= 0, ">= 0", names)


def unit_interval(group: str, obj, *names: str) -> None:
    """Each field is in [0, 1)."""
    _check(group, obj, lambda v: 0 <= v < 1, "in [0, 1)", names)


def cameras_subset(key: str, cameras, allow_empty: bool) -> None:
    unknown = set(cameras) - set(CAMERAS)
    if unknown or (not cameras and not allow_empty):
        raise UserInputError(f"config: {key} must be a {'' if allow_empty else 'non-empty '}"
                             f"subset of front, left, right, got {list(cameras)}")


@dataclass
class VehicleConfig:
    """highway-env's kinematic bicycle and our speed controller; steering is commanded in the
    paper's alpha units (sim.env)."""

    length_m: float = 5.0
    max_wheel_angle_deg: float = 35.0
    """Sets the minimum turning radius that track validation enforces."""
    max_accel: float = 3.0
    """m/s^2, the speed controller's limits (with max_decel)."""
    max_decel: float = 6.0
    speed_gain: float = 1.5
    """1/s: acceleration = gain * (target speed - speed), clipped."""
    max_speed: float = 30.0

    def validate(self) -> None:
        positive("vehicle", self, "length_m", "max_wheel_angle_deg", "max_accel", "max_decel",
                 "speed_gain", "max_speed")
        if not self.max_wheel_angle_deg < 80:
            raise UserInputError("config: vehicle.max_wheel_angle_deg must be below 80 degrees")


@dataclass
class CameraConfig:
    """The roof camera (and the paper's left/right cameras yawed by +-side_yaw_deg); frames are
    height x width x 3 uint8."""

    width: int = 256
    height: int = 144
    hfov_deg: float = 90.0
    mount_height_m: float = 1.5
    pitch_deg: float = 8.0
    """Downward; puts the horizon above the ROI."""
    side_yaw_deg: float = 3.0
    """gamma of the paper's Eq. 3cam."""
    texture_resolution_m: float = 0.1
    """Metres per pixel of the ground texture the cameras sample."""
    roi_top: int = 2
    """The ROI starts this many rows below the horizon."""
    roi_height: int = 59
    """The paper's 59 x 255 region of interest."""
    roi_width: int = 255

    def validate(self) -> None:
        positive("camera", self, "width", "height", "hfov_deg", "mount_height_m",
                 "texture_resolution_m", "roi_height", "roi_width")
        non_negative("camera", self, "side_yaw_deg", "roi_top")
        if not self.hfov_deg < 170:
            raise UserInputError("config: camera.hfov_deg must be below 170 degrees")
        if self.roi_width > self.width:
            raise UserInputError(f"config: camera.roi_width ({self.roi_width}) exceeds "
                                 f"camera.width ({self.width})")


@dataclass
class ExpertConfig:
    """The paper's rule-based expert (Eqs. SteeringCommand, RefDist, SpeedCommand) plus our
    feedback (README, "The expert")."""

    l_ref: float = 1.0
    """m, the look-ahead of alpha (Eq. RefDist)."""
    k_steering: float = 5.0
    v_cruise: float = 13.8
    """m/s, V_cruise of Eq. SpeedCommand."""
    k_speed: float = 10.0
    v_min: float = 3.0
    """Floor on the speed command, so a sharp turn never asks to stop."""
    k_lateral: float = 0.02
    """Ours: rad of steering per metre of lateral offset."""
    k_heading: float = 0.25
    """Ours: rad of steering per rad of heading error."""

    def validate(self) -> None:
        positive("expert", self, "l_ref", "k_steering", "v_cruise")
        non_negative("expert", self, "k_speed", "v_min", "k_lateral", "k_heading")
        if self.v_min > self.v_cruise:
            raise UserInputError("config: expert.v_min must not exceed expert.v_cruise")


@dataclass
class LabelsConfig:
    """Table "Threshold Values in Labeling Process" and the scale of the l2 metric (labels)."""

    tau_safe: float = 0.5
    tau_turn_deg: float = 0.25
    tau_speed_turn: float = 10.0
    tau_speed_straight: float = 13.75
    steering_deg_at_tau_safe: float = 0.25
    """The paper: tau_safe = 0.5 "yields 0.25 deg for the steering angle and 1 m/s for the
    speed difference"; each action error is scaled to make that hold."""
    speed_at_tau_safe: float = 1.0

    def validate(self) -> None:
        positive("labels", self, "tau_safe", "tau_turn_deg", "tau_speed_turn",
                 "tau_speed_straight", "steering_deg_at_tau_safe", "speed_at_tau_safe")


@dataclass
class EnvConfig:
    """The gymnasium env ``sdagger/Track-v0`` (sim.env)."""

    dt: float = 0.1
    """Seconds per env step (the policy runs at 10 Hz)."""
    substeps: int = 2
    """highway-env Vehicle.step calls per env step."""
    max_seconds: float = 1000.0
    """Truncation."""
    speed_history: int = 10
    """Length of the past speed profile in the observation."""
    cameras: list[str] = field(default_factory=lambda: ["front"])
    """Rendered into the observation: any of front, left, right; [] for none."""
    start_speed: float = 8.0
    start_lateral_jitter_m: float = 0.5
    """reset() and restarts draw the start pose around the centreline."""
    start_heading_jitter_deg: float = 3.0

    def validate(self) -> None:
        positive("env", self, "dt", "substeps", "max_seconds", "speed_history")
        non_negative("env", self, "start_speed", "start_lateral_jitter_m",
                     "start_heading_jitter_deg")
        cameras_subset("env.cameras", self.cameras, allow_empty=True)


@dataclass
class DataConfig:
    """Expert datasets (data.collect): D0's size, the cameras of Eq. 3cam, the perturbations."""

    d0_samples: int = 2800
    """The paper's D0: 2800 images (section Training)."""
    cameras: list[str] = field(default_factory=lambda: ["front"])
    """Every recorded state gives one sample per camera; [front, left, right] is the paper's
    three-camera set-up with Eq. 3cam labels (README, "Cameras")."""
    p_speed: float = 4.0
    """m/s taken off the side cameras' speed label (Eq. 3cam)."""
    side_steering_offset_deg: float = 0.75
    """Eq. 3cam's steering offset for the side cameras, in degrees of alpha units: left label =
    front - offset, right = front + offset. The paper uses its camera angle gamma, but in our
    units gamma (3 deg) asks for a curvature of gamma per metre; the expert's own answer to a
    view yawed by gamma is k_heading * gamma = 0.25 * 3 = 0.75 deg (tests/test_three_cameras.py
    derives it). A plain number: change it with expert.k_heading or camera.side_yaw_deg."""
    side_camera_labels: str = "eq3cam"
    """eq3cam: the paper's rule; expert: the expert's action at the yawed pose."""
    record_every: int = 3
    """Record one state every this many env steps."""
    episode_steps: int = 300
    """Expert rollouts restart at a random pose after this many steps."""
    steering_noise: float = 0.01
    """Ours: rad (alpha units), stationary std of the AR(1) steering perturbation of the
    executed action (labels stay the clean expert action)."""
    speed_noise: float = 3.0
    """Ours: m/s, stationary std of the speed perturbation."""
    noise_rho: float = 0.95
    """AR(1) coefficient per step (correlation time ~2 s)."""
    start_speed_min: float = 0.0
    """Rollout start speed, drawn uniformly in [min, max]."""
    start_speed_max: float = 14.0

    def validate(self) -> None:
        positive("data", self, "d0_samples", "record_every", "episode_steps", "start_speed_max")
        non_negative("data", self, "p_speed", "side_steering_offset_deg", "steering_noise",
                     "speed_noise", "start_speed_min")
        unit_interval("data", self, "noise_rho")
        cameras_subset("data.cameras", self.cameras, allow_empty=False)
        if self.side_camera_labels not in ("eq3cam", "expert"):
            raise UserInputError("config: data.side_camera_labels must be eq3cam or expert, "
                                 f"got {self.side_camera_labels!r}")
        if self.start_speed_min > self.start_speed_max:
            raise UserInputError("config: data.start_speed_min must not exceed start_speed_max")


@dataclass
class ModelConfig:
    """The multi-task network (learning.model, section Network Architecture)."""

    conv_channels: list[int] = field(default_factory=lambda: [12, 24, 32, 32])
    conv_kernels: list[list[int]] = field(
        default_factory=lambda: [[7, 11], [5, 5], [3, 3], [3, 3]]
    )
    """Large kernels on Conv1 and Conv2, as the paper's."""
    conv_strides: list[list[int]] = field(
        default_factory=lambda: [[2, 4], [2, 2], [2, 2], [1, 1]]
    )
    visual_fc: list[int] = field(default_factory=lambda: [64, 32])
    """The visual encoder's FCs; the last feeds the steering output."""
    lstm_hidden: int = 16
    """The LSTM over the past speed profile."""
    speed_fc: list[int] = field(default_factory=lambda: [16])
    """FCs after the LSTM."""
    head_fc: int = 32
    """Hidden width of the speed and class heads on [visual, speed] features."""

    def validate(self) -> None:
        positive("model", self, "lstm_hidden", "head_fc")
        layers = (len(self.conv_channels), len(self.conv_kernels), len(self.conv_strides))
        if len(set(layers)) != 1 or layers[0] < 2:
            raise UserInputError(
                "config: model.conv_channels, conv_kernels and conv_strides need the same "
                f"length (at least 2), got {layers}"
            )
        for key in ("conv_kernels", "conv_strides"):
            for pair in getattr(self, key):
                if len(pair) != 2 or min(pair) < 1:
                    raise UserInputError(f"config: model.{key} entries must be [h, w] >= 1")
        widths = [*self.conv_channels, *self.visual_fc, *self.speed_fc]
        if min(widths) < 1 or not self.visual_fc or not self.speed_fc:
            raise UserInputError("config: model layer widths must be >= 1 and lists non-empty")


@dataclass
class TrainConfig:
    """NAdam training (learning.train, section Training); conf/train/paper.yaml has the paper's
    values."""

    lr: float = 2e-3
    beta1: float = 0.9
    """NAdam betas[0] (the paper's "momentum")."""
    beta2: float = 0.999
    batch_size: int = 32
    epochs: int = 30
    brightness: float = 0.4
    """Random brightness scale in [1 - b, 1 + b] (section Data Preprocessing), training only."""
    class_holdout: float = 0.2
    """Share of samples held out from the regression heads to label the class head."""
    holdout_block: int = 60
    """Held-out samples are whole blocks of consecutive samples (no near-duplicates)."""
    class_epochs: int = 20
    """Class head epochs on the held-out split."""
    class_lr: float = 1e-3
    device: str = "auto"
    """auto: cuda when available, else cpu; or cpu, cuda, cuda:N."""
    threads: int | None = None
    """torch's CPU threads for a run; null: torch's default for `run`, cpus / workers for each
    `compare` job. Results are bit-identical only at the same thread count."""
    precision: str = "fp32"
    """Forward passes of training, rollouts and evaluation: fp32; bf16 (our variant: bfloat16
    autocast, float32 master weights and optimiser state; the losses, the LSTM and the class
    probabilities stay fp32; it moves the metrics); or auto: bf16 where the hardware has it
    natively (a CPU with AMX or AVX512-BF16, a CUDA device with bf16), else fp32. A run records
    the precision it resolved to in its config.yaml."""
    member_workers: int | None = None
    """Processes that train an ensemble's members side by side (learning.members), one torch
    thread each; 1: one after another in the run's process, still on one thread each. Members
    are bit-identical whatever the value. null: one per CPU core, at most the members (1 on
    CUDA); a run records the value it resolved to."""

    def validate(self) -> None:
        positive("train", self, "lr", "batch_size", "epochs", "holdout_block", "class_lr")
        non_negative("train", self, "class_epochs")
        unit_interval("train", self, "beta1", "beta2", "brightness", "class_holdout")
        if self.threads is not None and self.threads < 1:
            raise UserInputError(f"config: train.threads must be at least 1 (or null), got "
                                 f"{self.threads}")
        if self.precision not in PRECISIONS:
            raise UserInputError(f"config: train.precision must be one of "
                                 f"{', '.join(PRECISIONS)}, got {self.precision!r}")
        if self.member_workers is not None and self.member_workers < 1:
            raise UserInputError(f"config: train.member_workers must be at least 1 (or null), "
                                 f"got {self.member_workers}")
        if self.device not in ("auto", "cpu", "cuda") and not self.device.startswith("cuda:"):
            raise UserInputError(
                f"config: train.device must be auto, cpu or cuda[:N], got {self.device!r}"
            )


@dataclass
class EvalConfig:
    """Closed-loop evaluation (learning.evaluate)."""

    samples: int = 10000
    """Steps the learned policy drives alone (the paper's 10000 samples)."""
    cars: int = 4
    """Cars driving side by side (one batched inference per step), samples / cars steps each.
    16 (with ``loop.rollout_cars=16``) is the fast variant: 1.3x to 1.6x the inference rate of
    4, but other cars visit other states, so the metrics move."""

    def validate(self) -> None:
        positive("eval", self, "samples", "cars")


@dataclass
class LoopConfig:
    """Algorithm 1's loop (runs.loop): N iterations of T queries, the same for every algorithm."""

    algo: str = "selective"
    """Set by ``sdagger run --algo NAME``."""
    iterations: int = 10
    """N."""
    queries_per_iteration: int = 320
    """T: 10 batches of 32."""
    validation_samples: int = 1000
    """The pre-collected expert set for the weakness coefficients and the best pi_i."""
    test_tracks: list[str] = field(default_factory=lambda: ["test1", "test2", "test3"])
    """The paper's unseen test tracks: the best pi_i drives ``eval.samples`` steps on each."""
    stress_tracks: list[str] = field(default_factory=list)
    """Ours, beyond the paper: unseen tracks harder than the training track (tracks/README.md,
    "stress suite"), on which the best pi_i drives ``stress_samples`` steps each at the end;
    the paper preset lists all of them."""
    stress_samples: int = 8000
    """Steps on each stress track, all cars together: with ``eval.cars`` = 4, 2000 steps each,
    about 1.5 to 2 laps of a stress track per car, so that a clean lap is possible."""
    warm_start: bool = True
    """Retrain pi_i from pi_{i-1} for retrain_epochs instead of from scratch."""
    retrain_epochs: int = 3
    """Warm-started epochs over D_i per iteration (pi_0 gets train.epochs)."""
    max_rollout_steps: int = 32000
    """Car-steps of all cars per iteration: a guard against a policy that is never unsafe,
    about 10x what an iteration needs under ``calibrated``. An iteration that ends on it is
    logged as ``capped`` in iterations.csv, summary.json and the report."""
    rollout_cars: int = 4
    """Cars driving side by side in the aggregation rollouts (one batched inference per step),
    decided in a fixed order (car 0, 1, ...), so the query budget is exact whatever the count."""
    protocol: str = "paper"
    """How the interactive algorithms decide to hand over. ``paper``: each one's own fixed rule
    (SafeDAgger and Selective SafeDAgger P(unsafe) > 0.5, EnsembleDAgger's doubt threshold);
    ``calibrated`` (our variant): before every iteration the threshold is set so that
    ``query_rate`` of the states pi_i reaches driving alone would be queried."""
    query_rate: float = 0.1
    """``calibrated`` only: the share of pi_i's own states its rule is set to query."""
    calibration_steps: int = 1000
    """``calibrated`` only: car-steps pi_i drives alone, no expert, to set the threshold."""
    query_cameras: list[str] = field(default_factory=lambda: ["front"])
    """A query labels one state: one sample per camera listed."""

    def validate(self) -> None:
        for key in ("iterations", "queries_per_iteration", "validation_samples",
                    "retrain_epochs", "max_rollout_steps", "rollout_cars", "calibration_steps",
                    "stress_samples"):
            value = getattr(self, key)
            if value < 1:
                raise UserInputError(f"config: loop.{key} must be at least 1, got {value}")
        if self.protocol not in PROTOCOLS:
            raise UserInputError(f"config: loop.protocol must be one of {', '.join(PROTOCOLS)}, "
                                 f"got {self.protocol!r}")
        if not 0.0 < self.query_rate < 1.0:
            raise UserInputError(f"config: loop.query_rate must be in (0, 1), got "
                                 f"{self.query_rate}")
        cameras_subset("loop.query_cameras", self.query_cameras, allow_empty=False)


@dataclass
class Config:
    """Every group, plus the algorithm's own parameters (checked by its ``Params``)."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    labels: LabelsConfig = field(default_factory=LabelsConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    algo: dict[str, Any] = field(default_factory=dict)
    """``conf/algo/<name>.yaml``: the parameters of ``loop.algo`` (its Params dataclass)."""
    experiment: str = "default"
    """The preset (``conf/experiment/``); names the results folder."""
    seed: int = 0

    def validate(self) -> Config:
        """Each group's ranges, then the cross-group checks. Raises UserInputError naming
        the field."""
        for group in (self.vehicle, self.camera, self.expert, self.labels, self.env,
                      self.data, self.model, self.train, self.eval, self.loop):
            group.validate()
        if not self.experiment or "/" in self.experiment or self.experiment.startswith("."):
            raise UserInputError(f"config: experiment must be a plain name, got "
                                 f"{self.experiment!r}")
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
