"""INTERCEPT: GUIDANCE with proportional-navigation lead on the target, a prior that intercepts.

GUIDANCE flies the geodesic first leg to the pursuer's own last sighting: against an evader that
flees along the map's shortest paths it arrives where the evader was (0.04 success against the
geodesic evader on development seed 100, where APF+PN+G, which leads the target, scores 0.30).
This prior keeps GUIDANCE's geodesic guidance, its scaling to the bounds and its braking, and flies
APF+PN's proportional navigation while the pursuer sees the target, by APF+PN+G's rule (its PN
command and its test for "seen": tracking, the ``mode`` channel, with a sighting fresher than
``fresh_sighting`` of the memory horizon, the ``delay`` channel):

    v = v_max * r_hat + lateral(v_own) + N * lateral(v_rel)    (seen now: APF+PN's PN)
    v = v_max * g                                              (otherwise: GUIDANCE's command,
                                                                to the last sighting or the frontier)

where r is the line of sight (the ``target_dp`` block), ``lateral`` removes the component along it,
and ``v_rel`` is the last-known evader velocity minus the pursuer's own (``target_dv``). While the
evader is seen the line of sight is free, so the straight line replaces the geodesic leg; the
lateral terms cancel the rotation of the line of sight (with N = 1 they add the evader's own
velocity across it, a constant-bearing course). The gain is APF+PN's (N = 1, its stated rule: a
velocity command with an immediate response is stable for 0 < N < 2), never chosen by score. The
command is then scaled along its own direction to fit the body-frame bounds and braked on the
pursuer's LiDAR exactly as GUIDANCE's is. Every channel it reads is in the 50-D OURS-LITE profile,
so it needs no communication and a residual actor can start from it (``model.prior=intercept``).
A project addition: the paper has no such row.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule

from pursuit.baselines.guidance import GuidanceFollower, GuidancePrior, prior_arguments
from pursuit.env.keys import ACTION, OBS
from pursuit.env.layout import masked_slice
from pursuit.env.observation import POS_SCALE, VEL_SCALE

PROFILE = "lite"
PN_GAIN = 1.0  # APF+PN's N (baselines/apf_pn.py)
FRESH_SIGHTING = 0.05  # APF+PN's: a delay channel below this counts as "seen now"


class InterceptPrior(GuidancePrior):
    """`GuidancePrior` flying APF+PN's PN while the target is seen; ``target``, ``target_vel``,
    ``own_vel``, ``mode`` and ``delay`` are the slices of those blocks in the observation."""

    def __init__(self, guidance: slice, max_speed, *, target: slice, target_vel: slice, own_vel: slice,
                 mode: slice, delay: slice, pn_gain: float = PN_GAIN, fresh_sighting: float = FRESH_SIGHTING,
                 **kwargs):
        super().__init__(guidance, max_speed, **kwargs)
        self.target, self.target_vel, self.own_vel = target, target_vel, own_vel
        self.mode, self.delay = mode, delay
        self.pn_gain = float(pn_gain)
        self.fresh_sighting = float(fresh_sighting)

    def bare_command(self, observation: torch.Tensor) -> torch.Tensor:
        g = observation[..., self.guidance]
        r = observation[..., self.target] * POS_SCALE
        r_hat = r / r.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        v_rel = observation[..., self.target_vel] * VEL_SCALE
        v_own = observation[..., self.own_vel] * self.bound

        def lateral(v: torch.Tensor) -> torch.Tensor:
            return v - (v * r_hat).sum(-1, keepdim=True) * r_hat

        # Where the planner has no path (g = 0) the command stays zero, as GUIDANCE's does.
        seen = ((observation[..., self.mode] > 0.5) & (observation[..., self.delay] < self.fresh_sighting)
                & (g.abs().sum(-1, keepdim=True) > 0))
        pn = self.bound[0] * r_hat + lateral(v_own) + self.pn_gain * lateral(v_rel)
        v = torch.where(seen, pn, g * self.bound[0])
        scale = (self.bound / v.abs().clamp_min(1e-6)).amin(-1, keepdim=True).clamp(max=1.0)
        yaw = (self.yaw_gain * torch.atan2(g[..., 1:2], g[..., 0:1])).clamp(-1.0, 1.0)
        return torch.cat([v * scale / self.bound, yaw], -1)


def make_intercept_prior(env_config, model_config, blocks) -> InterceptPrior:
    """The intercepting prior over the observation of ``blocks``: GUIDANCE's arguments
    (`guidance.prior_arguments`) plus the target, own-velocity and mode slices it leads with."""
    args, kwargs = prior_arguments(env_config, model_config, blocks)
    slices = {name: masked_slice(blocks, block) for name, block in
              (("target", "target_dp"), ("target_vel", "target_dv"), ("own_vel", "self_v"), ("mode", "mode"),
               ("delay", "delay"))}
    missing = [name for name, s in slices.items() if s is None]
    if missing:
        raise ValueError("the intercepting prior reads the target Δp, Δv, own velocity, mode and delay "
                         f"blocks; the observation {list(blocks)} lacks some ({missing})")
    gain = float(model_config.get("prior_pn_gain", PN_GAIN))
    return InterceptPrior(*args, **slices, pn_gain=gain, **kwargs)


def make_intercept_policy(env_config, blocks, model_config) -> TensorDictModule:
    """INTERCEPT as a policy module (reads ("agents", "observation"), writes ("agents", "action"))."""
    return TensorDictModule(GuidanceFollower(make_intercept_prior(env_config, model_config, blocks)),
                            in_keys=[OBS], out_keys=[ACTION])
