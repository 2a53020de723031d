"""The baselines, learned and scripted, one registry: name -> display name, the observation profile,
critic and guidance, and the paper's rows and orderings (SPEC §8-§9).

Read by the training config (it refuses a scripted name: nothing to train), the evaluation (it
builds the scripted policies from here), the report (names, row order, the paper's orderings) and
``launch/paper.py`` (the grid's rows); ``tests/test_config.py`` holds every entry against its
``conf/baseline/<name>.yaml``. A new learned baseline is one yaml and one ``LearnedBaseline`` below
(docs/training.md); a new scripted one is a module in this package and one ``ScriptedBaseline``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from pursuit.baselines.apf_pn import make_apf_pn_policy
from pursuit.baselines.apf_pn_prior import PROFILE as APF_PN_PRIOR_PROFILE
from pursuit.baselines.apf_pn_prior import make_apf_pn_prior_policy
from pursuit.baselines.guidance import PROFILE as GUIDANCE_PROFILE
from pursuit.baselines.guidance import make_guidance_policy
from pursuit.baselines.intercept import PROFILE as INTERCEPT_PROFILE
from pursuit.baselines.intercept import make_intercept_policy
from pursuit.env.keys import ACTION
from pursuit.env.layout import PROFILES


@dataclass(frozen=True)
class LearnedBaseline:
    """A baseline trained by ``pursuit-train baseline=<name>``; its yaml says the same to Hydra."""

    name: str  # the baseline= name (conf/baseline/<name>.yaml)
    display: str  # its name in tables and plots
    profile: str = "lite"  # the actor's observation profile (pursuit.env.layout.PROFILES) ...
    blocks: tuple[str, ...] | None = None  # ... or an explicit block list, which replaces it
    algorithm: str = "ippo"  # the loss (conf/algorithm/<algorithm>.yaml)
    critic: str = "decentralised"  # decentralised (per-agent observation) | centralised (the state)
    guidance: str = "geodesic"  # env.guidance
    credit: str = "cgca"  # env.credit
    paper_row: bool = True  # a trained row of the paper's grid (launch/paper.py trains it)


@dataclass(frozen=True)
class ScriptedBaseline:
    name: str  # the baseline= name
    display: str  # its name in tables and plots
    profile: str  # the observation profile it reads (pursuit.env.layout.PROFILES)
    # (env, env config, run config) -> a policy module reading ("agents", "observation")
    make: Callable
    # False: a floor, not a row of the paper's grid (launch/paper.py evaluates the True ones)
    paper_grid: bool = True
    # env.guidance it flies on (conf/baseline/<name>.yaml says the same for the command line)
    guidance: str = "geodesic"
    paper_row: bool = False  # a row of the paper's own Stage-5 table (SPEC §9)
    config_file: bool = True  # False: no conf/baseline yaml (built by name in code only)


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
    return make_apf_pn_policy(env_cfg)


def _guidance(env, env_cfg, cfg):
    return make_guidance_policy(env_cfg, PROFILES[GUIDANCE_PROFILE], cfg.model)


def _intercept(env, env_cfg, cfg):
    return make_intercept_policy(env_cfg, PROFILES[INTERCEPT_PROFILE], cfg.model)


def _apf_pn_g_lite(env, env_cfg, cfg):
    return make_apf_pn_prior_policy(env_cfg, PROFILES[APF_PN_PRIOR_PROFILE], cfg.model)


def _random(env, env_cfg, cfg):
    return RandomPolicy(env.full_action_spec[ACTION].shape, device=env.device)


# SPEC §8's trained rows in the paper's order (its Stage-5 table), then the config-only ablations.
LEARNED: dict[str, LearnedBaseline] = {
    b.name: b
    for b in (
        LearnedBaseline("ours_lite", "OURS-LITE"),  # 50-D actor, geodesic guidance, CGCA, IPPO
        LearnedBaseline("full_obs", "FULL OBS", profile="full"),  # all 83 actor channels
        LearnedBaseline("euclidean", "EUCLIDEAN", guidance="euclidean"),  # straight-line guidance
        LearnedBaseline("local_no_gate", "LOCAL-NO-GATE", credit="no_gate"),  # no contribution gate
        LearnedBaseline("ctde_mappo", "CTDE MAPPO", algorithm="mappo", critic="centralised"),
        # OURS-LITE without the IMU block (47-D), an ablation defined by its yaml's block list
        LearnedBaseline("lite_no_imu", "LITE-NO-IMU", blocks=(
            "lidar", "target_dp", "target_dv", "self_v", "self_a", "guidance", "agent_id", "mode", "delay"),
            paper_row=False),
    )
}

SCRIPTED: dict[str, ScriptedBaseline] = {
    b.name: b
    for b in (
        # One controller, two guidances (the baseline's yaml sets env.guidance): APF+PN the
        # paper's local one (straight-line attraction), APF+PN+G the geodesic one (SPEC §8).
        ScriptedBaseline("apf_pn", "APF+PN", "full", _apf_pn, guidance="euclidean", paper_row=True),
        ScriptedBaseline("apf_pn_g", "APF+PN+G", "full", _apf_pn),
        ScriptedBaseline("guidance", "GUIDANCE", "lite", _guidance),  # baselines.guidance.PROFILE
        # GUIDANCE with PN lead on a tracked target (baselines.intercept), the intercepting prior.
        ScriptedBaseline("intercept", "INTERCEPT", "lite", _intercept),
        # APF+PN+G on the 50-D profile with the prior's braking (baselines.apf_pn_prior), the
        # prior of model.prior=apf_pn_g for OURS-LITE.
        ScriptedBaseline("apf_pn_g_lite", "APF+PN+G LITE", "lite", _apf_pn_g_lite),
        ScriptedBaseline("random", "RANDOM", "full", _random, paper_grid=False, config_file=False),
    )
}


def baselines() -> dict[str, LearnedBaseline | ScriptedBaseline]:
    """Every baseline by name, learned first (read at call time, so an entry added later counts)."""
    return {**LEARNED, **SCRIPTED}


def display_name(name: str) -> str:
    """A baseline's name in tables and plots; any other method name as given."""
    entry = baselines().get(name)
    return entry.display if entry is not None else name


def paper_rows() -> list[str]:
    """The baselines of the paper's Stage-5 table (SPEC §9), in its order: the learned, then APF+PN."""
    return [name for name, b in baselines().items() if b.paper_row]


# The paper's Stage-5 table orders the learned methods OURS-LITE > FULL OBS > EUCLIDEAN >
# LOCAL-NO-GATE > CTDE MAPPO by success. Each claim the report reads is one adjacent pair of that
# order, plus OURS-LITE above LOCAL-NO-GATE (the gate, the paper's central ablation) and CTDE MAPPO
# lowest read against OURS-LITE; (higher, lower) in the paper's reading.
PAPER_ORDERINGS = (
    ("ours_lite", "full_obs"),
    ("full_obs", "euclidean"),
    ("euclidean", "local_no_gate"),
    ("local_no_gate", "ctde_mappo"),
    ("ours_lite", "local_no_gate"),
    ("ours_lite", "ctde_mappo"),
)
