"""sdagger: interactive imitation learning for self-driving (Bicer et al., Selective SafeDAgger)."""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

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
