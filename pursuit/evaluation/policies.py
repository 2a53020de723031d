"""Where a policy to evaluate or render comes from: a checkpoint, a scripted baseline, or itself.

One home for `PolicySource` and its constructors, so that evaluation, rendering and the report
build policies the same way and no module below the apps imports an app.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from pursuit.env.keys import ACTION
from pursuit.evaluation.config import EvalConfigError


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


SCRIPTED = ("apf_pn", "guidance", "random")


class RandomPolicy:
    """Uniform actions in [-1, 1] from its own generator: the floor any policy should beat."""

    def __init__(self, action_shape, seed: int = 0, device="cpu"):
        self.action_shape = tuple(action_shape)
        self.generator = torch.Generator(device=device).manual_seed(seed)
        self.device = device

    def __call__(self, td):
        # The batch from the input, so it also serves a compacted evaluation env of fewer sub-envs.
        shape = (*td.batch_size, *self.action_shape[td.batch_dims:])
        action = torch.rand(shape, generator=self.generator, device=self.device) * 2 - 1
        td.set(ACTION, action)
        return td


def scripted_config(name: str, profile: str = "full") -> DictConfig:
    """A run config (pursuit.config.Config defaults) for a policy that needs no training."""
    from pursuit.config import Config

    cfg = OmegaConf.structured(Config)
    cfg.baseline.name = name
    cfg.baseline.profile = profile
    return cfg


def scripted_source(name: str) -> PolicySource:
    if name == "apf_pn":
        from pursuit.baselines.apf_pn import make_apf_pn_policy

        return PolicySource(
            "apf_pn",
            "full",
            scripted_config("apf_pn"),
            lambda env, env_cfg: make_apf_pn_policy(env_cfg),
            {"baseline": "apf_pn"},
        )
    if name == "guidance":
        from pursuit.baselines.guidance import PROFILE, make_guidance_policy
        from pursuit.env.layout import PROFILES

        cfg = scripted_config("guidance", PROFILE)
        return PolicySource(
            "guidance",
            PROFILE,
            cfg,
            lambda env, env_cfg: make_guidance_policy(env_cfg, PROFILES[PROFILE], cfg.model.prior_yaw_gain),
            {"baseline": "guidance"},
        )
    if name == "random":

        def make(env, env_cfg):
            return RandomPolicy(env.full_action_spec[ACTION].shape, device=env.device)

        return PolicySource("random", "full", scripted_config("random"), make, {"baseline": "random"})
    raise EvalConfigError(
        f"baseline={name} is not a scripted policy ({', '.join(SCRIPTED)}); "
        "evaluate a trained one with checkpoint=PATH"
    )


def checkpoint_source(path: str, device: str = "cpu") -> PolicySource:
    """A trained policy: the checkpoint's own config rebuilds the actor, its weights are loaded."""
    from pursuit.training.builders import config_from_yaml, policy_from_checkpoint
    from pursuit.training.checkpoint import LAST, load_checkpoint

    file = Path(path)
    if file.is_dir():
        file = next((c for c in (file / "checkpoints" / LAST, file / LAST) if c.is_file()), file)
    if not file.is_file():
        raise EvalConfigError(
            f"checkpoint={path} is not a checkpoint file or a run dir holding checkpoints/{LAST}; "
            "pass an existing one"
        )
    payload = load_checkpoint(file)
    cfg = config_from_yaml(payload["config"])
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
