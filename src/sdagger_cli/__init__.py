"""sdagger: interactive imitation learning for self-driving (Bicer et al., Selective SafeDAgger)."""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

ENV_ID = "sdagger/Track-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="sdagger_cli.sim.env:TrackEnv")
