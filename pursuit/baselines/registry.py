"""The scripted baselines, one registry: name -> display name, the observation profile it reads and
its factory. The training config refuses these names (nothing to train), the evaluation builds
their policies from here and the report names them from here; a new scripted baseline is one
module in this package and one entry below."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from pursuit.env.keys import ACTION


@dataclass(frozen=True)
class ScriptedBaseline:
    name: str  # the baseline= name
    display: str  # its name in tables and plots
    profile: str  # the observation profile it reads (pursuit.env.layout.PROFILES)
    # (env, env config, run config) -> a policy module reading ("agents", "observation")
    make: Callable
    trained_baselines_compare_to_it: bool = True  # False: a floor, not a row of the report's tables
    # env.guidance it flies on (conf/baseline/<name>.yaml says the same for the command line)
    guidance: str = "geodesic"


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


def _apf_pn(env, env_cfg, cfg):
    from pursuit.baselines.apf_pn import make_apf_pn_policy

    return make_apf_pn_policy(env_cfg)


def _guidance(env, env_cfg, cfg):
    from pursuit.baselines.guidance import PROFILE, make_guidance_policy
    from pursuit.env.layout import PROFILES

    return make_guidance_policy(env_cfg, PROFILES[PROFILE], cfg.model)


def _intercept(env, env_cfg, cfg):
    from pursuit.baselines.intercept import PROFILE, make_intercept_policy
    from pursuit.env.layout import PROFILES

    return make_intercept_policy(env_cfg, PROFILES[PROFILE], cfg.model)


def _random(env, env_cfg, cfg):
    return RandomPolicy(env.full_action_spec[ACTION].shape, device=env.device)


SCRIPTED: dict[str, ScriptedBaseline] = {
    b.name: b
    for b in (
        # One controller, two guidances (the baseline's yaml sets env.guidance): APF+PN the
        # paper's local one (straight-line attraction), APF+PN+G the geodesic one (SPEC §8).
        ScriptedBaseline("apf_pn", "APF+PN", "full", _apf_pn, guidance="euclidean"),
        ScriptedBaseline("apf_pn_g", "APF+PN+G", "full", _apf_pn),
        ScriptedBaseline("guidance", "GUIDANCE", "lite", _guidance),  # baselines.guidance.PROFILE
        # GUIDANCE with PN lead on a tracked target (baselines.intercept), the intercepting prior.
        ScriptedBaseline("intercept", "INTERCEPT", "lite", _intercept),
        ScriptedBaseline("random", "RANDOM", "full", _random, trained_baselines_compare_to_it=False),
    )
}
