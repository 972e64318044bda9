"""Typed configuration: one dataclass per Hydra config group (``conf/<group>/``), each with
its fields documented where they are declared: the simulated world's groups in config.world,
Algorithm 1's loop in config.loop, the data, model, training and evaluation groups here, and
:class:`Config`, which holds them all. Every numeric field is declared with its range
(config.ranges.ranged, stated in its docstring) and each ``validate()`` checks them with the
one config.ranges.check_ranges, then what spans its fields (the ROI inside the frame, a
frame's memory); :meth:`Config.validate` runs them all, then the checks that span groups. The
algorithms' ``Params`` use the same two.

Only config.load turns YAML into these dataclasses; the rest of the code only sees them. Every
failure is one UserInputError line naming the field.
"""

from __future__ import annotations

import importlib.util
from dataclasses import asdict, dataclass, field
from typing import Any

from sdagger_cli.config.loop import (  # noqa: F401  re-exported: the loop group is Config's
    BUDGET_FILLS,
    PROTOCOLS,
    SELECTIONS,
    LoopConfig,
    round_horizon,
)
from sdagger_cli.config.ranges import check_choice, check_ranges, ranged, unique
from sdagger_cli.config.world import (
    CameraConfig,
    EnvConfig,
    ExpertConfig,
    LabelsConfig,
    VehicleConfig,
    cameras_subset,
)
from sdagger_cli.errors import UserInputError

PRECISIONS = ("fp32", "bf16", "auto")
"""``train.precision``'s values (learning.precision)."""
LAST_BATCHES = ("merge", "keep")
"""``train.last_batch``'s values (learning.train.batch_bounds)."""

PROTOCOL_VERSION = 4
"""The version of what a seed computes: bumped by any change that moves a metric of a run made
with the same config and seed (a new default, a different random stream, a new rule), so that
records made before and after it are never mixed. Recorded as ``protocol_version`` in each run's
config.yaml (a config.yaml without the key is version 1) and compared by ``--resume``; each
version's changes are in docs/CHANGELOG.md."""


MAX_DATASET_BYTES = 8 << 30
"""D_N, the aggregated dataset, holds at most 8 GiB of ROI images (the paper's scale, 2800 +
10 x 320 samples of 59 x 255 x 3, is 0.27 GiB)."""
MAX_SEED = 2**31 - 1
"""Seeds are in [0, MAX_SEED] (the config's and every command's --seed)."""
MAX_MODEL_PARAMETERS = 1 << 26
"""The network holds at most 64 Mi parameters: 256 MiB of float32 (the default about 60 k)."""


@dataclass
class DataConfig:
    """Expert datasets (data.collect): D0's size, the cameras of Eq. 3cam, the perturbations."""

    d0_samples: int = ranged(2800, 1, 1_000_000)
    """The paper's D0: 2800 images (section Training); in [1, 1e6]."""
    cameras: list[str] = field(default_factory=lambda: ["front"])
    """Every recorded state gives one sample per camera; [front, left, right] is the paper's
    three-camera set-up with Eq. 3cam labels (README, "Cameras"). Each at most once."""
    p_speed: float = ranged(4.0, 0.0, 100.0)
    """m/s taken off the side cameras' speed label (Eq. 3cam), in [0, 100]."""
    side_steering_offset_deg: float = ranged(0.75, 0.0, 90.0)
    """Eq. 3cam's steering offset for the side cameras, in degrees of alpha units, in [0, 90]:
    left label = front - offset, right = front + offset. The paper uses its camera angle gamma,
    but in our units gamma (3 deg) asks for a curvature of gamma per metre; the expert's own
    answer to a view yawed by gamma is k_heading * gamma = 0.25 * 3 = 0.75 deg
    (tests/test_three_cameras.py derives it). A plain number: change it with expert.k_heading
    or camera.side_yaw_deg."""
    side_camera_labels: str = "eq3cam"
    """eq3cam: the paper's rule; expert: the expert's action at the yawed pose."""
    record_every: int = ranged(3, 1, 1000)
    """Record one state every this many env steps, in [1, 1000]."""
    episode_steps: int = ranged(300, 1, 1_000_000)
    """Expert rollouts restart at a random pose after this many steps, in [1, 1e6]."""
    steering_noise: float = ranged(0.01, 0.0, 1.0)
    """Ours: rad (alpha units), in [0, 1], stationary std of the AR(1) steering perturbation
    of the executed action (labels stay the clean expert action)."""
    speed_noise: float = ranged(3.0, 0.0, 30.0)
    """Ours: m/s, in [0, 30], stationary std of the speed perturbation."""
    noise_rho: float = ranged(0.95, 0.0, 1.0, hi_open=True)
    """AR(1) coefficient per step (correlation time ~2 s), in [0, 1)."""
    start_speed_min: float = ranged(0.0, 0.0, 100.0)
    """Rollout start speed, drawn uniformly in [min, max]; both in [0, 100], min <= max."""
    start_speed_max: float = ranged(14.0, 0.0, 100.0, lo_open=True)

    def validate(self) -> None:
        check_ranges("data", self)
        cameras_subset("data.cameras", self.cameras, allow_empty=False)
        unique("data.cameras", self.cameras)
        if self.side_camera_labels not in ("eq3cam", "expert"):
            raise UserInputError("config: data.side_camera_labels must be eq3cam or expert, "
                                 f"got {self.side_camera_labels!r}")
        if self.start_speed_min > self.start_speed_max:
            raise UserInputError("config: data.start_speed_min must not exceed start_speed_max")
        if self.record_every > self.episode_steps:
            raise UserInputError(f"config: data.record_every ({self.record_every}) exceeds "
                                 f"data.episode_steps ({self.episode_steps}): every episode "
                                 "would record only its first state")


@dataclass
class ModelConfig:
    """The multi-task network (learning.model, section Network Architecture). Layer widths in
    [1, 4096] (conv channels [1, 1024]), kernels and strides [h, w] in [1, 64], 2 to 8 conv
    layers and 1 to 8 FCs per list; the network must fit the camera ROI and hold at most
    MAX_MODEL_PARAMETERS (learning.model.check_model, before any work)."""

    conv_channels: list[int] = ranged([12, 24, 32, 32], 1, 1024, length=(2, 8))
    conv_kernels: list[list[int]] = ranged([[7, 11], [5, 5], [3, 3], [3, 3]], 1, 64,
                                           length=(2, 8))
    """Large kernels on Conv1 and Conv2, as the paper's."""
    conv_strides: list[list[int]] = ranged([[2, 4], [2, 2], [2, 2], [1, 1]], 1, 64,
                                           length=(2, 8))
    visual_fc: list[int] = ranged([64, 32], 1, 4096, length=(1, 8))
    """The visual encoder's FCs; the last feeds the steering output."""
    lstm_hidden: int = ranged(16, 1, 1024)
    """The LSTM over the past speed profile, in [1, 1024]."""
    speed_fc: list[int] = ranged([16], 1, 4096, length=(1, 8))
    """FCs after the LSTM."""
    head_fc: int = ranged(32, 1, 4096)
    """Hidden width of the speed and class heads on [visual, speed] features, in [1, 4096]."""
    wheel_angle_input: bool = False
    """Ours, a named variant (an observable label, docs/protocol.md): the previous executed steering
    command (alpha units; it sets the wheel angle, hence the slip the expert's course feedback
    sees) enters beside the speed profile, as the last column of the speed-profile row
    (sim.env.TrackEnv.policy_profile), and feeds the steering, speed and class heads."""

    def validate(self) -> None:
        check_ranges("model", self)
        layers = (len(self.conv_channels), len(self.conv_kernels), len(self.conv_strides))
        if len(set(layers)) != 1:
            raise UserInputError(
                "config: model.conv_channels, conv_kernels and conv_strides need the same "
                f"length, got {layers}"
            )
        for key in ("conv_kernels", "conv_strides"):
            for pair in getattr(self, key):
                if len(pair) != 2:
                    raise UserInputError(f"config: model.{key} entries must be [h, w], got "
                                         f"{list(pair)}")


DEVICE_WORDS = "auto, cpu, cuda or cuda:N"


@dataclass
class TrainConfig:
    """NAdam training (learning.train, section Training); conf/train/paper.yaml has the paper's
    values."""

    lr: float = ranged(2e-3, 0.0, 1.0, lo_open=True)
    """In (0, 1]."""
    beta1: float = ranged(0.9, 0.0, 1.0, hi_open=True)
    """NAdam betas[0] (the paper's "momentum"), in [0, 1)."""
    beta2: float = ranged(0.999, 0.0, 1.0, hi_open=True)
    """In [0, 1)."""
    batch_size: int = ranged(32, 1, 65536)
    """In [1, 65536]."""
    epochs: int = ranged(30, 1, 10000)
    """In [1, 10000]."""
    last_batch: str = "merge"
    """An epoch's remainder (n mod batch_size samples): ``merge`` (protocol 3) joins it to the
    last full batch; ``keep`` (protocol 2 and before) trains on it as a batch of its own, so
    an epoch could end on an update from 4 samples (learning.train.batch_bounds)."""
    brightness: float = ranged(0.4, 0.0, 1.0, hi_open=True)
    """Random brightness scale in [1 - b, 1 + b] (section Data Preprocessing), training only;
    b in [0, 1)."""
    class_holdout: float = ranged(0.2, 0.0, 1.0, hi_open=True)
    """Share of samples held out from the regression heads to label the class head, in
    [0, 1)."""
    holdout_block: int = ranged(60, 1, 1_000_000)
    """Held-out samples are whole blocks of consecutive samples (no near-duplicates); in
    [1, 1e6]."""
    class_epochs: int = ranged(20, 0, 10000)
    """Class head epochs on the held-out split, in [0, 10000]."""
    class_lr: float = ranged(1e-3, 0.0, 1.0, lo_open=True)
    """In (0, 1]."""
    device: str = "auto"
    """auto: cuda when available, else cpu; or cpu, cuda, cuda:N (resolved before any work:
    learning.policy.resolve_device). A run records the device it resolved to (cpu or cuda:N)
    in its config.yaml, so a resume or a reused shared start on another kind is refused."""
    device_name: str | None = None
    """The GPU a run computed on (torch.cuda.get_device_name), null on the CPU: written by the
    run beside ``device`` (runs.loop.resolve_hardware), never read as a setting."""
    threads: int = ranged(1, 1, 1024)
    """torch's CPU threads for training, in [1, 1024], the same for `run` and every `compare` job
    on any machine: results are bit-identical only at the same thread count, and the committed
    records ran at 1 (compare, 2 cpus / 2 workers). Recorded in config.yaml; --resume compares
    it."""
    precision: str = "fp32"
    """Forward passes of training, rollouts and evaluation: fp32 (the default); bf16 (our
    variant: bfloat16 autocast, float32 master weights and optimiser state; the losses, the
    LSTM and the class probabilities stay fp32; it moves the metrics); or auto: bf16 where the
    hardware has it natively (a CPU with AMX or AVX512-BF16, a CUDA device with bf16), else
    fp32. A run records the precision it resolved to in its config.yaml."""
    member_workers: int | None = ranged(1, 1, 256)
    """Processes that train an ensemble's members side by side (learning.members), one torch
    thread each, in [1, 256]; 1 (the default): one after another in the run's process, still
    on one thread each; null: one per CPU core, at most the members (1 on CUDA). Members are
    bit-identical whatever the value, so it is not compared on resume (RUN_ONLY_KEYS). 2 paid
    only at full scale on free cores (docs/speed.md)."""

    def validate(self) -> None:
        check_ranges("train", self)
        check_choice("train.precision", self.precision, PRECISIONS)
        check_choice("train.last_batch", self.last_batch, LAST_BATCHES)
        name, _, index = self.device.partition(":")
        if not (self.device in ("auto", "cpu", "cuda")
                or (name == "cuda" and index.isascii() and index.isdigit())):
            raise UserInputError(
                f"config: train.device must be {DEVICE_WORDS}, got {self.device!r}"
            )


@dataclass
class EvalConfig:
    """Closed-loop evaluation (learning.evaluate)."""

    samples: int = ranged(10000, 1, 10_000_000)
    """Steps the learned policy drives alone (the paper's 10000 samples), in [1, 1e7]."""
    cars: int = ranged(4, 1, 256)
    """Cars driving side by side (one batched inference per step), samples / cars steps each;
    in [1, 256] and at most ``samples`` (and ``loop.stress_samples``). 16 (with
    ``loop.rollout_cars=16``) is the fast variant: 1.3x to 1.6x the inference rate of 4, but
    other cars visit other states, so the metrics move."""

    def validate(self) -> None:
        check_ranges("eval", self)
        if self.cars > self.samples:
            raise UserInputError(f"config: eval.cars ({self.cars}) exceeds eval.samples "
                                 f"({self.samples}): a car would drive no step")


LOGGERS = ("none", "tensorboard")
"""The values of :attr:`Config.logger`."""

RUN_ONLY_KEYS = ("logger", "train.member_workers")
"""Settings that change no metric: a run resumes, and compare reuses it, whatever they are."""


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
    logger: str = "none"
    """The experiment tracker: ``none``, or ``tensorboard`` (scalars under ``<run>/tb/``, the
    ``tb`` extra; runs.tracker). It changes no metric, so a run may resume under another."""
    seed: int = ranged(0, 0, MAX_SEED)
    """The run's seed, in [0, MAX_SEED]: set from ``sdagger run --seed`` or the compare job's
    seed when the run starts (runs.loop.Run), so config.yaml records the seed that
    ran. Not an override (config.load refuses ``seed=``)."""
    protocol_version: int = ranged(PROTOCOL_VERSION, PROTOCOL_VERSION, PROTOCOL_VERSION)
    """:data:`PROTOCOL_VERSION` of the code that made the run; not an override."""

    def validate(self) -> Config:
        """Each group's ranges, then the cross-group checks. Raises UserInputError naming
        the field."""
        for group in (self.vehicle, self.camera, self.expert, self.labels, self.env,
                      self.data, self.model, self.train, self.eval, self.loop):
            group.validate()
        check_ranges("", self)
        if self.loop.stress_tracks and self.loop.stress_samples < self.eval.cars:
            raise UserInputError(f"config: loop.stress_samples ({self.loop.stress_samples}) is "
                                 f"below eval.cars ({self.eval.cars}): a car would drive no "
                                 "step")
        samples = (self.data.d0_samples * len(self.data.cameras) + self.loop.iterations
                   * self.loop.queries_per_iteration * len(self.loop.query_cameras))
        size = samples * self.camera.roi_height * self.camera.roi_width * 3
        if size > MAX_DATASET_BYTES:
            raise UserInputError(
                f"config: the dataset would hold {samples} ROI images of "
                f"{self.camera.roi_height} x {self.camera.roi_width} ({size / 2**30:.1f} GiB, "
                "over 8 GiB): lower data.d0_samples, loop.iterations or "
                "loop.queries_per_iteration, or the ROI")
        if self.protocol_version != PROTOCOL_VERSION:
            raise UserInputError(f"config: protocol_version is {self.protocol_version}, this "
                                 f"code makes version {PROTOCOL_VERSION}")
        if not self.experiment or "/" in self.experiment or self.experiment.startswith("."):
            raise UserInputError(f"config: experiment must be a plain name, got "
                                 f"{self.experiment!r}")
        check_choice("logger", self.logger, LOGGERS)
        if self.logger == "tensorboard" and importlib.util.find_spec("tensorboard") is None:
            raise UserInputError("config: logger=tensorboard needs the tensorboard package "
                                 "(pip install 'sdagger[tb]')")
        return self

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
