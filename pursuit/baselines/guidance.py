"""GUIDANCE: the residual actor's prior flown alone, a scripted reference (no training).

The learned baselines of ``+experiment=paper_cpu`` are residual actors (``model.guidance_prior``):
their loc is the guidance-following command of ``GuidancePrior`` (below) plus the network's
output. This policy is that command with the network's output at zero, i.e. what an untrained
residual actor does greedily: fly along the pursuer's own body-frame guidance direction at the
highest speed the bounds allow, holding its heading (``model.prior_yaw_gain`` 0, since 2026-12-22;
earlier runs turned toward it at 2 action units per radian). It reads only the OURS-LITE observation's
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

# The observation profile it reads (the guidance block is in every profile; lite is OURS-LITE's).
PROFILE = "lite"


class GuidancePrior(nn.Module):
    """The base command of a residual actor (``model.guidance_prior``) in action units.

    Fly along the guidance direction g (body frame, SPEC §5) at the highest speed the body-frame
    bounds allow, scaled along g so the direction survives saturation, with a yaw rate toward g:

        v = s * v_x_max * g,   s = min(1, min_k bound_k / |v_x_max * g_k|)
        yaw rate = clip(k_psi * atan2(g_y, g_x))

    k_psi (``model.prior_yaw_gain``) is 0 by default: the prior holds its heading. A body-frame
    velocity command computed at one heading and executed at another is rotated by the heading
    turned in between, so under an action delay every turn of the heading also turns the flight
    off the planned leg; only a constant heading makes the command mean the same at any delay
    (docs/planner.md, "Delay"). The learned residual may still turn.

    It reads only the pursuer's own guidance channel, so it adds no communication. Where g is zero
    (no path) the command is zero. ``command`` is the command; ``forward`` is the earlier
    ``pre_tanh`` form (``model.prior_form``): the command's atanh at ``saturation`` of full scale
    added to a TanhNormal's loc, kept so that checkpoints trained with it load unchanged.
    """

    def __init__(self, guidance: slice, max_speed, yaw_gain: float = 0.0, saturation: float = 0.95):
        super().__init__()
        self.guidance = guidance
        self.register_buffer("bound", torch.as_tensor(max_speed, dtype=torch.float32))
        self.yaw_gain = float(yaw_gain)
        self.saturation = float(saturation)

    def command(self, observation: torch.Tensor) -> torch.Tensor:
        """The guidance-following command [..., 4] in [-1, 1]."""
        g = observation[..., self.guidance]
        v = g * self.bound[0]
        scale = (self.bound / v.abs().clamp_min(1e-6)).amin(-1, keepdim=True).clamp(max=1.0)
        yaw = (self.yaw_gain * torch.atan2(g[..., 1:2], g[..., 0:1])).clamp(-1.0, 1.0)
        return torch.cat([v * scale / self.bound, yaw], -1)

    def forward(self, observation: torch.Tensor, loc: torch.Tensor) -> torch.Tensor:
        return loc + torch.atanh(self.command(observation) * self.saturation)


class GuidanceFollower(nn.Module):
    """observation [..., obs_dim] -> action [..., 4] in the [-1, 1] action scale: the prior's
    command, the greedy action of an untrained residual actor (``model.prior_form=action``)."""

    def __init__(self, prior: GuidancePrior):
        super().__init__()
        self.prior = prior

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.prior.command(observation)


def make_guidance_policy(env_config, blocks, yaw_gain: float = 0.0) -> TensorDictModule:
    """GUIDANCE as a policy module over the observation of ``blocks`` (reads ("agents",
    "observation"), writes ("agents", "action")); ``yaw_gain`` is ``model.prior_yaw_gain``."""
    guidance = masked_slice(blocks, "guidance")
    if guidance is None:
        raise ValueError(
            f"the guidance follower needs the guidance block; the observation has {list(blocks)}"
        )
    prior = GuidancePrior(guidance, tuple(float(x) for x in env_config.max_speed), yaw_gain=yaw_gain)
    return TensorDictModule(GuidanceFollower(prior), in_keys=[OBS], out_keys=[ACTION])
