"""The arithmetic of the network's forward passes (``train.precision``): fp32, or bfloat16
autocast with float32 master weights and optimiser state.

:func:`resolve_precision` turns ``auto`` into what the hardware has: bf16 where a CPU has
AMX or AVX512-BF16 that oneDNN may use (it runs bf16 convolutions and matmuls natively there:
``SDAGGER_KERNELS=native``, since the kernels are capped at AVX2 by default) or a CUDA device
supports bf16 natively (compute capability 8.0 and later, learning.cuda.native_bf16); fp32
elsewhere (emulated bf16, on a CPU without those units or a V100 or T4, is slower than fp32).
:func:`autocast` is the context every forward pass of training, rollouts and evaluation runs
in; under fp32 it is a no-op, so fp32 numbers are those of a plain forward pass.
"""

from __future__ import annotations

import os
from contextlib import nullcontext
from functools import cache
from pathlib import Path

import torch

from sdagger_cli import ATEN_CAPABILITY_ENV, ONEDNN_ISA_ENV
from sdagger_cli.learning.cuda import native_bf16

CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")
"""/proc/cpuinfo flags of native bf16 arithmetic (either is enough for oneDNN)."""


@cache
def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags from /proc/cpuinfo (empty where there is none)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return frozenset()
    for line in text.splitlines():
        if line.startswith("flags"):
            return frozenset(line.split(":", 1)[1].split())
    return frozenset()


ISA_CAPS_WITHOUT_BF16 = ("SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX512_CORE",
                         "AVX512_CORE_VNNI")
"""Values of ``ONEDNN_MAX_CPU_ISA`` below AVX512-BF16: oneDNN emulates bf16 under them, as it
does under the default AVX2 cap (sdagger_cli._cap_cpu_kernels)."""


def onednn_isa_cap() -> str:
    """The instruction set oneDNN is capped at, as set (sdagger_cli._cap_cpu_kernels sets
    AVX2 by default); empty where none is."""
    return os.environ.get(ONEDNN_ISA_ENV, "")


def cap_came_too_late() -> bool:
    """ATen was asked for AVX2 kernels but runs wider ones: torch had run a kernel before
    ``sdagger_cli`` was imported and set the cap (an API script that used torch first), so
    neither ATen nor oneDNN took it and the floats are the host's own."""
    return (os.environ.get(ATEN_CAPABILITY_ENV, "").lower() == "avx2"
            and torch.backends.cpu.get_cpu_capability().startswith("AVX512"))


def cpu_has_bf16() -> bool:
    """Native bf16 on this CPU: AMX or AVX512-BF16 (the flags, or torch's own probe), and no
    oneDNN ISA cap below them."""
    if onednn_isa_cap().upper() in ISA_CAPS_WITHOUT_BF16:
        return False
    probes = (getattr(torch.cpu, "_is_amx_tile_supported", None),
              getattr(torch.cpu, "_is_avx512_bf16_supported", None))
    return bool(cpu_flags() & set(CPU_BF16_FLAGS)) or any(p() for p in probes if p)


def device_has_bf16(device: torch.device) -> bool:
    if device.type == "cuda":
        return native_bf16(device)
    return device.type == "cpu" and cpu_has_bf16()


def resolve_precision(precision: str, device: torch.device) -> str:
    """``fp32`` or ``bf16``: ``auto`` becomes bf16 where ``device`` has native bf16."""
    if precision == "auto":
        return "bf16" if device_has_bf16(device) else "fp32"
    return precision


def autocast(precision: str, device: torch.device):
    """The context of a forward pass: bf16 autocast on ``device``, or nothing (fp32)."""
    if resolve_precision(precision, device) != "bf16":
        return nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)
