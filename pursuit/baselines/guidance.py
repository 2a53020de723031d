"""GUIDANCE: the residual actor's prior flown alone, a scripted reference (no training).

The learned baselines of ``+experiment=paper_cpu`` are residual actors (``model.guidance_prior``):
their loc is the guidance-following command of ``pursuit.models.GuidancePrior`` plus the network's
output. This policy is that command with the network's output at zero, i.e. what an untrained
residual actor does greedily: fly along the pursuer's own body-frame guidance direction at the
highest speed the bounds allow and turn toward it. It reads only the OURS-LITE observation's
guidance channel. Scoring it beside a learned run says how much learning added to the planner,
and, under a stress suite, whether a failure belongs to the planner's feedback or to the learned
residual (docs/evaluation.md). A project addition: the paper has no such row.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from pursuit.env.keys import ACTION, OBS
from pursuit.env.layout import masked_slice
from pursuit.models import GuidancePrior

# The observation profile it reads (the guidance block is in every profile; lite is OURS-LITE's).
PROFILE = "lite"


class GuidanceFollower(nn.Module):
    """observation [..., obs_dim] -> action [..., 4] in the [-1, 1] action scale: the prior's
    command, the greedy action of an untrained residual actor (``model.prior_form=action``)."""

    def __init__(self, prior: GuidancePrior):
        super().__init__()
        self.prior = prior

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.prior.command(observation)


def make_guidance_policy(env_config, blocks, yaw_gain: float = 2.0) -> TensorDictModule:
    """GUIDANCE as a policy module over the observation of ``blocks`` (reads ("agents",
    "observation"), writes ("agents", "action")); ``yaw_gain`` is ``model.prior_yaw_gain``."""
    guidance = masked_slice(blocks, "guidance")
    if guidance is None:
        raise ValueError(
            f"the guidance follower needs the guidance block; the observation has {list(blocks)}"
        )
    prior = GuidancePrior(guidance, tuple(float(x) for x in env_config.max_speed), yaw_gain=yaw_gain)
    return TensorDictModule(GuidanceFollower(prior), in_keys=[OBS], out_keys=[ACTION])
