"""APF+PN+G as a residual actor's prior (``model.prior=apf_pn_g``), and its scripted row.

INTERCEPT (baselines.intercept) keeps GUIDANCE's straight command and adds PN's lead; against the
repulsive evader its straight line of sight flies into walls (0.55 success, 0.44 collision on
development seed 100, where GUIDANCE scores 0.92 / 0.03), and against the geodesic evader it scores
0.20 where APF+PN+G scores 0.30. APF+PN+G differs from it by the potential field: Khatib's
obstacle repulsion on the pursuer's own LiDAR and, where the observation carries the teammate
block, the teammate repulsion (baselines/apf_pn.py). This prior is that controller, read through
the observation the actor has, with the gains of APF+PN+G's stated rule (never chosen by score):

- on the 83-D full profile (FULL OBS) it is APF+PN+G's command exactly;
- on the 50-D lite profile (OURS-LITE) the teammate block is masked, so there is no teammate
  repulsion: the scripted row ``baseline=apf_pn_g_lite`` (APF+PN+G LITE) flies this form;
- with ``model.prior_brake`` (the residual preset's default) the command is then braked on the
  LiDAR exactly as GUIDANCE's is (`GuidancePrior.brake`); the scripted row brakes the same way;
- its yaw turn is APF+PN+G's (2 action units per radian toward the attraction), so
  ``model.prior_yaw_gain``, GUIDANCE's, does not apply to it.

An untrained residual actor's greedy action is this command exactly (tests/test_apf_pn_prior.py).
A project addition: the paper has no such prior.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule

from pursuit.baselines.apf_pn import ApfPnController
from pursuit.baselines.guidance import GuidanceFollower, GuidancePrior, prior_arguments
from pursuit.env.keys import ACTION, OBS

PROFILE = "lite"  # the scripted row's profile (APF+PN+G LITE); FULL OBS's prior reads "full"


class ApfPnPrior(GuidancePrior):
    """`GuidancePrior` whose bare command is APF+PN's (``controller``) on the same observation."""

    def __init__(self, guidance: slice, max_speed, *, controller: ApfPnController, **kwargs):
        super().__init__(guidance, max_speed, **kwargs)
        self.controller = controller

    def bare_command(self, observation: torch.Tensor) -> torch.Tensor:
        return self.controller(observation)


def make_apf_pn_prior(env_config, model_config, blocks) -> ApfPnPrior:
    """APF+PN+G's controller over the observation of ``blocks``, with GUIDANCE's braking
    arguments (`guidance.prior_arguments`); ``model.prior_pn_gain`` is its N (1, APF+PN's)."""
    args, kwargs = prior_arguments(env_config, model_config, blocks)
    controller = ApfPnController(
        tuple(float(x) for x in env_config.max_speed), blocks=tuple(blocks),
        lidar_range=float(env_config.lidar_range), pn_gain=float(model_config.get("prior_pn_gain", 1.0)))
    return ApfPnPrior(*args, controller=controller, **kwargs)


def make_apf_pn_prior_policy(env_config, blocks, model_config) -> TensorDictModule:
    """The prior as a policy module (reads ("agents", "observation"), writes ("agents", "action"))."""
    return TensorDictModule(GuidanceFollower(make_apf_pn_prior(env_config, model_config, blocks)),
                            in_keys=[OBS], out_keys=[ACTION])
