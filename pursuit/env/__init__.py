"""The batched pursuit-evasion environment (SPEC §2-§7).

`PursuitEnv` is imported lazily: `pursuit.env.config` (the Hydra schema) must stay importable
without pulling in torchrl.
"""

from pursuit.env.config import STAGES, EnvConfig, EnvConfigError, RewardConfig, resolve_env_config

__all__ = ["STAGES", "EnvConfig", "EnvConfigError", "PursuitEnv", "RewardConfig", "resolve_env_config"]


def __getattr__(name):
    if name == "PursuitEnv":
        from pursuit.env.pursuit_env import PursuitEnv  # lazy: keeps `import pursuit.env` light

        return PursuitEnv
    raise AttributeError(f"module 'pursuit.env' has no attribute {name!r}")
