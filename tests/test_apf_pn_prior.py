"""model.prior=apf_pn_g (pursuit/baselines/apf_pn_prior.py): APF+PN+G's controller as a residual
prior, read through the actor's observation; checked against the scripted controller itself."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from test_train_models import N_AGENTS, action_spec, model_cfg
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.baselines.apf_pn import ApfPnController, make_apf_pn_policy
from pursuit.baselines.guidance import make_guidance_policy
from pursuit.baselines.priors import make_prior
from pursuit.env.config import EnvConfig
from pursuit.env.layout import BLOCKS, OBS_DIM, PROFILES
from pursuit.training.models import make_actor

ENV = OmegaConf.structured(EnvConfig)
LITE, FULL = PROFILES["lite"], PROFILES["full"]
BARE = {"prior": "apf_pn_g", "prior_yaw_gain": 0.0, "prior_brake": False}
LITE_INDEX = torch.cat([torch.arange(BLOCKS[b].start, BLOCKS[b].stop) for b in LITE])


def full_observations(n: int, seed: int = 0) -> torch.Tensor:
    """Random 83-D observations with walls and teammates close enough to push, half of them seeing
    the target now."""
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(n, N_AGENTS, OBS_DIM, generator=g) * 2 - 1
    obs[..., BLOCKS["lidar"].slice] = torch.rand(n, N_AGENTS, 26, generator=g) * 0.5  # walls at 0-15 m
    mates = obs[..., BLOCKS["teammates"].slice].unflatten(-1, (3, 8))
    mates[..., 0:3] *= 0.1  # within ~6 m
    mates[..., 7] = 1.0  # alive
    guidance = BLOCKS["guidance"].slice
    obs[..., guidance] = torch.nn.functional.normalize(obs[..., guidance], dim=-1)
    obs[..., BLOCKS["mode"].slice] = (torch.rand(n, N_AGENTS, 1, generator=g) > 0.5).float()
    obs[..., BLOCKS["delay"].slice] = 0.0
    return obs


def td_of(obs: torch.Tensor) -> TensorDict:
    return TensorDict({("agents", "observation"): obs}, batch_size=obs.shape[:1])


def prior_action(obs: torch.Tensor, blocks, model) -> torch.Tensor:
    return make_prior(ENV, model, blocks).command(obs)


def test_on_the_full_profile_it_is_apf_pn_g_exactly():
    obs = full_observations(64)
    scripted = make_apf_pn_policy(ENV)(td_of(obs))["agents", "action"]
    torch.testing.assert_close(prior_action(obs, FULL, BARE), scripted, atol=0, rtol=0)


def test_on_the_lite_profile_it_is_apf_pn_g_without_the_teammate_term():
    obs = full_observations(64, seed=1)
    lite = obs[..., LITE_INDEX]
    no_mates = ApfPnController(tuple(ENV.max_speed), lidar_range=float(ENV.lidar_range),
                               teammate_gain=0.0)(obs)
    torch.testing.assert_close(prior_action(lite, LITE, BARE), no_mates, atol=0, rtol=0)
    # The teammates push in the full controller, so the two forms differ (the test can fail).
    full = make_apf_pn_policy(ENV)(td_of(obs))["agents", "action"]
    assert (full - no_mates).abs().amax() > 0.05


def test_the_prior_brakes_as_guidance_does():
    """With model.prior_brake the command is the controller's, braked on the LiDAR by GUIDANCE's rule."""
    obs = full_observations(64, seed=2)[..., LITE_INDEX]
    braking = {**BARE, "prior_brake": True}
    prior = make_prior(ENV, braking, LITE)
    torch.testing.assert_close(prior.command(obs), prior.brake(obs, prior.controller(obs)), atol=0, rtol=0)
    assert (prior.command(obs) - prior.controller(obs)).abs().amax() > 0.01  # walls within 15 m brake


def test_it_is_the_greedy_action_of_an_untrained_residual_actor():
    """model.prior=apf_pn_g, braking and brake_residual as the residual preset has them: the actor
    as built flies the scripted row APF+PN+G LITE, which differs from GUIDANCE."""
    torch.manual_seed(0)
    model = model_cfg(prior="apf_pn_g", guidance_prior=True, prior_brake=True, brake_residual=True)
    actor = make_actor(model, len(LITE_INDEX), N_AGENTS, action_spec(), prior=make_prior(ENV, model, LITE))
    td = td_of(full_observations(64, seed=3)[..., LITE_INDEX])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        residual = actor(td.clone())["agents", "action"]
    from pursuit.baselines.apf_pn_prior import make_apf_pn_prior_policy

    scripted = make_apf_pn_prior_policy(ENV, LITE, model)(td.clone())["agents", "action"]
    torch.testing.assert_close(residual, scripted, atol=0, rtol=0)
    guidance = make_guidance_policy(ENV, LITE, model)(td.clone())["agents", "action"]
    assert (scripted - guidance).abs().amax() > 0.05


def test_a_profile_without_the_lidar_is_refused():
    with pytest.raises(ValueError, match="APF\\+PN reads"):
        make_prior(ENV, {"prior": "apf_pn_g"},
                   ["target_dp", "target_dv", "self_v", "guidance", "mode", "delay"])
