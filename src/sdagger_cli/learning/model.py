"""The paper's multi-task network (section Network Architecture, after its ref. c6).

- Visual encoder: convolutions (large kernels on Conv1 and Conv2) and fully connected layers;
  its last FC feeds the steering output.
- Speed encoder: an LSTM over the past speed profile, then fully connected layers.
- Speed and 7-way trajectory class (Eq. multi-class) from [visual features, speed features].
- ReLU everywhere. Losses: MAE for steering and speed, cross-entropy for the class.

Inputs are normalised by the caller (train.Policy): images in [0, 1] as (B, 3, H, W), speeds
standardised; outputs are standardised steering and speed, and class logits. Images enter in
channels_last memory order (a permuted (B, H, W, 3) batch), which is the fast layout on CPU.

Under the named variant ``model.wheel_angle_input`` the speed row carries one more
column, the previous executed steering command (standardised as the steering target): it skips
the LSTM and joins the visual features, so the steering head and both other heads see it.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from sdagger_cli.config.schema import MAX_MODEL_PARAMETERS, ModelConfig
from sdagger_cli.errors import UserInputError
from sdagger_cli.labels import CLASS_NAMES


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers with ReLU after each."""
    layers: list[nn.Module] = []
    for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(n_in, n_out), nn.ReLU()]
    return nn.Sequential(*layers)


def conv_feature_shape(cfg: ModelConfig, roi_shape: tuple[int, int]) -> tuple[int, int]:
    """(height, width) of the last convolution's feature map on a ``roi_shape`` image, as
    nn.Conv2d computes it without padding or dilation: n -> (n - k) // s + 1 per layer. Plain
    arithmetic, so a network built on the meta device runs no forward pass (whose meta kernels
    import torch._dynamo: 1.3 s on a process's first config or checkpoint check, docs/speed.md).
    ValueError where a kernel is larger than the feature map it sees."""
    height, width = roi_shape
    for kernel, stride in zip(cfg.conv_kernels, cfg.conv_strides, strict=True):
        if kernel[0] > height or kernel[1] > width:
            raise ValueError(f"a {kernel[0]} x {kernel[1]} kernel on a {height} x {width} map")
        height, width = (height - kernel[0]) // stride[0] + 1, (width - kernel[1]) // stride[1] + 1
    return height, width


class MultiTaskNet(nn.Module):
    def __init__(self, cfg: ModelConfig, roi_shape: tuple[int, int] = (59, 255)):
        super().__init__()
        self.roi_shape = tuple(roi_shape)
        convs: list[nn.Module] = []
        channels = 3
        for width, kernel, stride in zip(
            cfg.conv_channels, cfg.conv_kernels, cfg.conv_strides, strict=True
        ):
            convs += [nn.Conv2d(channels, width, tuple(kernel), tuple(stride)), nn.ReLU()]
            channels = width
        self.conv = nn.Sequential(*convs, nn.Flatten())
        height, width = conv_feature_shape(cfg, self.roi_shape)
        n_flat = cfg.conv_channels[-1] * height * width
        self.visual_fc = mlp([n_flat, *cfg.visual_fc])
        self.wheel_angle_input = bool(cfg.wheel_angle_input)
        n_visual = cfg.visual_fc[-1] + int(self.wheel_angle_input)
        self.steering = nn.Linear(n_visual, 1)
        self.lstm = nn.LSTM(1, cfg.lstm_hidden, batch_first=True)
        self.speed_fc = mlp([cfg.lstm_hidden, *cfg.speed_fc])
        n_joint = n_visual + cfg.speed_fc[-1]
        self.speed_head = nn.Sequential(*mlp([n_joint, cfg.head_fc]), nn.Linear(cfg.head_fc, 1))
        self.class_head = nn.Sequential(
            *mlp([n_joint, cfg.head_fc]), nn.Linear(cfg.head_fc, len(CLASS_NAMES))
        )

    def features(self, images: torch.Tensor, speeds: torch.Tensor) -> torch.Tensor:
        """[visual, speed] features: (B, visual_fc[-1] + speed_fc[-1]); under
        ``wheel_angle_input`` the speed row's last column joins the visual part (one more)."""
        visual = self.visual_fc(self.conv(images))
        if self.wheel_angle_input:
            visual = torch.cat([visual, speeds[:, -1:]], dim=1)
            speeds = speeds[:, :-1]
        # The LSTM stays fp32 under bf16 autocast (train.precision): its recurrence compounds
        # bf16's 8-bit mantissa over the speed profile, and its few FLOPs gain nothing. On
        # CUDA it is IEEE fp32, not cuDNN's default TF32, once learning.cuda.pin_numerics ran.
        with torch.autocast(images.device.type, enabled=False):
            _, (hidden, _) = self.lstm(speeds.float().unsqueeze(-1))
        return torch.cat([visual, self.speed_fc(hidden[-1])], dim=1)

    def heads(self, joint: torch.Tensor, n_visual: int):
        steering = self.steering(joint[:, :n_visual]).squeeze(1)
        return steering, self.speed_head(joint).squeeze(1), self.class_head(joint)

    def forward(self, images: torch.Tensor, speeds: torch.Tensor):
        """(steering, speed, class logits): (B,), (B,), (B, 7)."""
        return self.heads(self.features(images, speeds), self.steering.in_features)


def check_model(cfg: ModelConfig, roi_shape: tuple[int, int], where: str = "config") -> int:
    """The network of ``cfg`` built once on torch's meta device (nothing allocated, nothing
    computed) against the camera ROI: every convolution must fit the feature map it sees and
    the whole hold at most MAX_MODEL_PARAMETERS. Returns its parameter count; one
    UserInputError line starting with ``where`` otherwise. Call it before any work."""
    try:
        with torch.device("meta"):
            model = MultiTaskNet(cfg, roi_shape)
    except (RuntimeError, ValueError):
        raise UserInputError(
            f"{where}: model.conv_kernels {cfg.conv_kernels} with model.conv_strides "
            f"{cfg.conv_strides} do not fit the {roi_shape[0]} x {roi_shape[1]} camera ROI "
            "(a kernel is larger than the feature map it sees)") from None
    count = sum(p.numel() for p in model.parameters())
    if count > MAX_MODEL_PARAMETERS:
        raise UserInputError(f"{where}: the model would hold {count} parameters, over "
                             f"{MAX_MODEL_PARAMETERS} (model.conv_channels, visual_fc, ...)")
    return count


def init_weights(model: nn.Module, generator: torch.Generator) -> nn.Module:
    """Deterministic initialisation from ``generator`` (no global seeding).

    Kaiming-uniform weights for the ReLU layers, zero biases, PyTorch's default LSTM range.
    """
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, nn.Conv2d | nn.Linear):
                nn.init.kaiming_uniform_(module.weight, nonlinearity="relu", generator=generator)
                nn.init.zeros_(module.bias)
            elif isinstance(module, nn.LSTM):
                bound = 1 / math.sqrt(module.hidden_size)
                for param in module.parameters():
                    nn.init.uniform_(param, -bound, bound, generator=generator)
    return model


def build_model(cfg: ModelConfig, generator: torch.Generator, roi_shape=(59, 255)) -> MultiTaskNet:
    model = init_weights(MultiTaskNet(cfg, roi_shape), generator)
    return model.to(memory_format=torch.channels_last)


def multitask_loss(outputs, steering, speed, classes=None) -> dict[str, torch.Tensor]:
    """MAE steering + MAE speed (+ cross-entropy class when ``classes`` is given)."""
    # The losses are fp32 whatever the forward pass's precision: bf16 outputs are cast up
    # first, so the loss (and the gradient it seeds) is not rounded to bf16.
    pred_steering, pred_speed, logits = (t.float() for t in outputs)
    losses = {
        "steering": F.l1_loss(pred_steering, steering),
        "speed": F.l1_loss(pred_speed, speed),
    }
    if classes is not None:
        losses["class"] = F.cross_entropy(logits, classes)
    losses["total"] = sum(losses.values())
    return losses
