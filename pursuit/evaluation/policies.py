"""Where a policy to evaluate or render comes from: a checkpoint, a scripted baseline, or itself.

One home for `PolicySource` and its constructors, so that evaluation, rendering and the report
build policies the same way and no module below the apps imports an app.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from pursuit.baselines.registry import (
    SCRIPTED,
    RandomPolicy,  # noqa: F401  (re-exported)
)
from pursuit.config import Config
from pursuit.evaluation.config import EvalConfigError
from pursuit.names import plain_name
from pursuit.training.builders import config_from_yaml, policy_from_checkpoint
from pursuit.training.checkpoint import LAST, checkpoint_file, load_checkpoint


@dataclass
class PolicySource:
    """A policy to evaluate, independent of where it came from (a checkpoint or a scripted baseline)."""

    method: str  # the name in tables and plots
    profile: str | list  # the observation profile the policy reads
    config: DictConfig | None  # the full run config (pursuit.config.Config) its env is built from
    make_policy: Callable[[EnvBase, DictConfig], Callable[[TensorDictBase], TensorDictBase]]
    meta: dict

    @property
    def env_config(self) -> DictConfig:
        return self.config.env


def scripted_config(name: str, profile: str = "full") -> DictConfig:
    """A run config (pursuit.config.Config defaults) for a policy that needs no training."""
    cfg = OmegaConf.structured(Config)
    cfg.baseline.name = name
    cfg.baseline.profile = profile
    return cfg


def scripted_source(name: str) -> PolicySource:
    """A scripted baseline of the registry (pursuit.baselines.registry) as a policy source."""
    if name not in SCRIPTED:
        raise EvalConfigError(
            f"baseline={name} is not a scripted policy ({', '.join(SCRIPTED)}); "
            "evaluate a trained one with checkpoint=PATH"
        )
    entry = SCRIPTED[name]
    cfg = scripted_config(name, entry.profile)
    cfg.env.guidance = entry.guidance
    return PolicySource(name, entry.profile, cfg, lambda env, env_cfg: entry.make(env, env_cfg, cfg),
                        {"baseline": name})


def checkpoint_source(path: str, device: str = "cpu") -> PolicySource:
    """A trained policy: the checkpoint's own config rebuilds the actor, its weights are loaded."""
    file = checkpoint_file(path)
    if file is None:
        raise EvalConfigError(
            f"checkpoint={path} is not a checkpoint file or a run dir holding checkpoints/{LAST}; "
            "pass an existing one"
        )
    payload = load_checkpoint(file)
    cfg = config_from_yaml(payload["config"])
    plain_name(cfg.baseline.name, f"checkpoint {file}: baseline.name")  # names the output folders
    blocks = cfg.baseline.blocks
    profile = list(blocks) if blocks else str(cfg.baseline.profile)

    def make(env, env_cfg):
        policy, _ = policy_from_checkpoint(file, env=env, device=device)
        return policy

    meta = {
        "checkpoint": str(file.resolve()),
        "frames": payload.get("frames"),
        "iteration": payload.get("iteration"),
        "train_seed": cfg.get("seed"),
        "baseline": str(cfg.baseline.name),
    }
    return PolicySource(str(cfg.baseline.name), profile, cfg, make, meta)


def policy_source(spec):
    """A `PolicySource` from itself, a scripted baseline name or a checkpoint path."""
    if not isinstance(spec, str | Path):
        return spec
    return scripted_source(str(spec)) if str(spec) in SCRIPTED else checkpoint_source(str(spec))
