"""sdagger: interactive imitation learning for self-driving (Bicer et al., Selective SafeDAgger)."""

import os as _os
import platform as _platform

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ONEDNN_ISA_ENV = "ONEDNN_MAX_CPU_ISA"
"""oneDNN's cap on the instruction set it dispatches to (read by learning.precision)."""

ATEN_CAPABILITY_ENV = "ATEN_CPU_CAPABILITY"
"""ATen's cap on its vectorised CPU kernels (read by learning.precision)."""

KERNELS_ENV = "SDAGGER_KERNELS"
"""``SDAGGER_KERNELS=native`` lets torch pick the host's widest CPU kernels; by default they
are capped at AVX2 (:func:`_cap_cpu_kernels`)."""

KERNELS_CHOICES = ("avx2", "native")
"""The values :data:`KERNELS_ENV` takes (unset or empty: ``avx2``); any other is refused by
:func:`sdagger_cli.environment.check_environment`."""


def _cap_cpu_kernels() -> None:
    """Cap torch's CPU kernels at AVX2 on x86, so that one seed and config give the same
    floats on every AVX2 host, AVX-512 ones included: oneDNN's convolutions round differently
    on AVX-512, enough to move a run's validation l2 in the third decimal. Both variables are
    read when torch first runs a kernel, so setting them at import is early enough; a value
    the user set is kept."""
    if _os.environ.get(KERNELS_ENV) == "native":  # a bad value keeps the cap (and is refused)
        return
    if _platform.machine().lower() in ("x86_64", "amd64"):
        _os.environ.setdefault(ONEDNN_ISA_ENV, "AVX2")
        _os.environ.setdefault(ATEN_CAPABILITY_ENV, "avx2")


_cap_cpu_kernels()

ENV_ID = "sdagger/Track-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="sdagger_cli.sim.env:TrackEnv")


_API = ("Grid", "evaluate", "load_config", "load_policy", "make_env", "make_expert",
        "plan_grid", "run_experiment", "run_grid", "write_report")
"""The Python API (``sdagger_cli.api``), re-exported here on first use so that
``import sdagger_cli`` stays light (no torch, no Hydra)."""


def __getattr__(name: str):
    if name in _API:
        import importlib

        return getattr(importlib.import_module("sdagger_cli.api"), name)
    raise AttributeError(f"module 'sdagger_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
