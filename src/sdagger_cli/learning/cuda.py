"""What a CUDA run pins and records, so that its numbers hold (docs/robustness.md, "GPUs").

:func:`pin_numerics` makes fp32 mean IEEE fp32 and every kernel deterministic before the first
kernel runs: torch 2.13's cuDNN convolutions and LSTMs otherwise compute fp32 in TF32 on Ampere
and later (``fp32_precision`` 'tf32' by default), and cuDNN's autotuner, its nondeterministic
algorithms and cuBLAS's split-K workspaces let the same seed give other floats from run to run.
Pinned, a run is identical across runs on the same GPU model, driver and software; never
between the CPU and a GPU, nor between GPU models.

:func:`device_record` is the device a run records (config.yaml's ``train.device`` and
``train.device_name``) and :func:`cuda_versions` what its checkpoints add to ``versions``.
"""

from __future__ import annotations

import os

import torch

CUBLAS_WORKSPACE = ":4096:8"
"""``CUBLAS_WORKSPACE_CONFIG`` for deterministic cuBLAS (set before its first call)."""

NATIVE_BF16_CAPABILITY = (8, 0)
"""The first compute capability with bf16 arithmetic units (Ampere); older GPUs (V100, T4)
only emulate it, slower than fp32."""


def fp32_backends() -> tuple:
    """The backends whose ``fp32_precision`` decides between IEEE fp32 and TF32."""
    return (torch.backends.cudnn.conv, torch.backends.cudnn.rnn, torch.backends.cuda.matmul)


def native_bf16(device: torch.device) -> bool:
    """Whether the CUDA ``device`` computes bf16 natively: compute capability 8.0 or later, and
    torch agrees without counting emulation."""
    return (torch.cuda.is_available()
            and tuple(torch.cuda.get_device_capability(device)) >= NATIVE_BF16_CAPABILITY
            and torch.cuda.is_bf16_supported(including_emulation=False))


def pin_numerics() -> None:
    """IEEE fp32 in cuDNN's convolutions and LSTMs and in cuBLAS's matmuls, cuDNN deterministic
    without its autotuner, torch's deterministic algorithms (an op without one raises), and
    cuBLAS's deterministic workspace (an earlier ``CUBLAS_WORKSPACE_CONFIG`` is kept). Call it
    before the first CUDA kernel; it sets process-wide flags, so only for a CUDA run."""
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    for backend in fp32_backends():
        backend.fp32_precision = "ieee"
    torch.backends.cudnn.deterministic = True
    torch.backends.cudnn.benchmark = False
    torch.use_deterministic_algorithms(True)


def device_record(device: torch.device) -> tuple[str, str | None]:
    """(``train.device``, ``train.device_name``) as a run records them: ``cpu`` and none, or
    ``cuda:N`` and the GPU's name (its numbers hold only on that model)."""
    if device.type != "cuda":
        return device.type, None
    index = 0 if device.index is None else device.index
    return f"cuda:{index}", torch.cuda.get_device_name(index)


def cuda_versions(device: torch.device) -> dict[str, str]:
    """The CUDA runtime and cuDNN versions torch computes with on ``device`` (none on the
    CPU): a checkpoint's ``versions`` name them beside torch's."""
    if device.type != "cuda":
        return {}
    return {"cuda": str(torch.version.cuda), "cudnn": str(torch.backends.cudnn.version())}
