"""INTERCEPT (pursuit.baselines.intercept): GUIDANCE with proportional-navigation lead while the
target is seen. Checked against PN's rule by hand, against GUIDANCE where it must be GUIDANCE, and
as the greedy action of an untrained residual actor with model.prior=intercept."""

from __future__ import annotations

import pytest
import torch
from omegaconf import OmegaConf
from test_train_models import N_AGENTS, OBS_DIM, action_spec, model_cfg, obs_td
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.baselines.guidance import make_guidance_policy
from pursuit.baselines.intercept import make_intercept_policy
from pursuit.baselines.priors import make_prior
from pursuit.env.config import EnvConfig
from pursuit.env.layout import PROFILES, masked_slice
from pursuit.env.observation import POS_SCALE, VEL_SCALE
from pursuit.training.models import make_actor

ENV = OmegaConf.structured(EnvConfig)
LITE = PROFILES["lite"]
BARE = {"prior_yaw_gain": 0.0, "prior_brake": False}
S = {name: masked_slice(LITE, name)
     for name in ("target_dp", "target_dv", "self_v", "guidance", "mode", "delay")}


def seen_crossing(batch: int = 1):
    """A target 30 m ahead (body x) crossing the line of sight at +5 m/s along y, the pursuer at
    rest, the guidance straight at it, seen now."""
    td = obs_td(batch)
    obs = td["agents", "observation"]
    obs[...] = 0.0
    obs[..., 0:26] = 1.0  # open space
    obs[..., S["target_dp"]] = torch.tensor([30.0, 0.0, 0.0]) / POS_SCALE
    obs[..., S["target_dv"]] = torch.tensor([0.0, 5.0, 0.0]) / VEL_SCALE
    obs[..., S["guidance"]] = torch.tensor([1.0, 0.0, 0.0])
    obs[..., S["mode"]] = 1.0
    obs[..., S["delay"]] = 0.0
    return td


def test_it_leads_a_target_crossing_the_line_of_sight_by_pns_rule():
    """v = 8 r_hat + N x lateral((0, 5, 0)) = (8, 5, 0) m/s, r_hat = (1, 0, 0), N = 1; the v_y
    bound (4 m/s) scales it along itself to (6.4, 4, 0), i.e. (0.8, 1, 0) of the bounds. GUIDANCE
    flies (1, 0, 0): at the target's last position."""
    td = seen_crossing()
    lead = make_intercept_policy(ENV, LITE, BARE)(td.clone())["agents", "action"]
    expected = torch.tensor([0.8, 1.0, 0.0, 0.0]).expand(1, N_AGENTS, 4)
    torch.testing.assert_close(lead, expected, atol=1e-6, rtol=0)
    chase = make_guidance_policy(ENV, LITE, BARE)(td.clone())["agents", "action"]
    torch.testing.assert_close(chase, torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(1, N_AGENTS, 4))
    # The gain scales the lead: N = 0.5 -> (8, 2.5, 0) m/s, inside the bounds.
    half = make_intercept_policy(ENV, LITE, {**BARE, "prior_pn_gain": 0.5})(td.clone())["agents", "action"]
    torch.testing.assert_close(half, torch.tensor([1.0, 2.5 / 4.0, 0.0, 0.0]).expand(1, N_AGENTS, 4))


def test_while_seen_it_flies_the_line_of_sight_not_the_geodesic_leg():
    """Seen now, the straight line of sight is free: PN flies r_hat (body x) at full speed even where
    the guidance's leg bends away (body y); GUIDANCE follows the leg."""
    td = seen_crossing()
    obs = td["agents", "observation"]
    obs[..., S["target_dv"]] = 0.0
    obs[..., S["guidance"]] = torch.tensor([0.0, 1.0, 0.0])
    lead = make_intercept_policy(ENV, LITE, BARE)(td.clone())["agents", "action"]
    torch.testing.assert_close(lead, torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(1, N_AGENTS, 4))
    chase = make_guidance_policy(ENV, LITE, BARE)(td.clone())["agents", "action"]
    torch.testing.assert_close(chase, torch.tensor([0.0, 1.0, 0.0, 0.0]).expand(1, N_AGENTS, 4))


def test_the_lead_cancels_the_line_of_sights_rotation_from_a_moving_pursuer():
    """Own velocity (2, 1, 0) m/s and relative velocity (0, 3, 0): lateral(v_own) + lateral(v_rel)
    = (0, 1, 0) + (0, 3, 0), the evader's own velocity across the line of sight (4 m/s)."""
    td = seen_crossing()
    obs = td["agents", "observation"]
    obs[..., S["self_v"]] = torch.tensor([2.0, 1.0, 0.0]) / torch.tensor(ENV.max_speed)
    obs[..., S["target_dv"]] = torch.tensor([0.0, 3.0, 0.0]) / VEL_SCALE
    lead = make_intercept_policy(ENV, LITE, BARE)(td)["agents", "action"]
    torch.testing.assert_close(lead[..., :3], (torch.tensor([8.0, 4.0, 0.0]) / torch.tensor([8.0, 4.0, 3.0]))
                               .expand(1, N_AGENTS, 3), atol=1e-6, rtol=0)


@pytest.mark.parametrize("case", ["unseen", "stale", "no_path"])
def test_it_is_guidance_where_the_target_is_not_seen_now(case):
    """Searching (mode 0), a sighting older than APF+PN's fresh threshold, or no planned path:
    GUIDANCE's command exactly, over random observations, braking included."""
    torch.manual_seed(0)
    td = obs_td(64)
    obs = td["agents", "observation"]
    obs[..., S["guidance"]] = torch.nn.functional.normalize(torch.randn(64, N_AGENTS, 3), dim=-1)
    obs[..., 0:26] = torch.rand(64, N_AGENTS, 26)
    obs[..., S["mode"]] = 0.0 if case == "unseen" else 1.0
    obs[..., S["delay"]] = 0.5 if case == "stale" else 0.0
    if case == "no_path":
        obs[..., S["guidance"]] = 0.0
    model = {"prior_yaw_gain": 0.0, "prior_brake": True}
    lead = make_intercept_policy(ENV, LITE, model)(td.clone())["agents", "action"]
    chase = make_guidance_policy(ENV, LITE, model)(td.clone())["agents", "action"]
    assert torch.equal(lead, chase)
    # ... and where it is seen now, the two differ (the test can fail).
    obs[..., S["mode"]], obs[..., S["delay"]] = 1.0, 0.0
    obs[..., S["guidance"]] = torch.nn.functional.normalize(torch.randn(64, N_AGENTS, 3), dim=-1)
    assert not torch.equal(make_intercept_policy(ENV, LITE, model)(td.clone())["agents", "action"],
                           make_guidance_policy(ENV, LITE, model)(td.clone())["agents", "action"])


def test_it_is_the_greedy_action_of_an_untrained_residual_actor():
    """model.prior=intercept: as built, the action form's head at zero, the actor flies INTERCEPT,
    braking and brake_residual included, on observations where it leads."""
    torch.manual_seed(1)
    model = model_cfg(prior="intercept", guidance_prior=True, brake_residual=True)
    prior = make_prior(ENV, model, LITE)
    actor = make_actor(model, OBS_DIM, N_AGENTS, action_spec(), prior=prior)
    td = obs_td(64)
    obs = td["agents", "observation"]
    obs[..., S["guidance"]] = torch.nn.functional.normalize(torch.randn(64, N_AGENTS, 3), dim=-1)
    obs[..., 0:26] = torch.rand(64, N_AGENTS, 26)
    obs[..., S["mode"]] = 1.0
    obs[..., S["delay"]] = 0.0
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        residual = actor(td.clone())["agents", "action"]
    scripted = make_intercept_policy(ENV, LITE, model)(td.clone())["agents", "action"]
    torch.testing.assert_close(residual, scripted, atol=0, rtol=0)
    guidance = make_guidance_policy(ENV, LITE, model)(td.clone())["agents", "action"]
    assert (scripted - guidance).abs().amax() > 0.05  # the lead is there


def test_a_profile_without_the_target_blocks_is_refused():
    with pytest.raises(ValueError, match="intercepting prior"):
        make_prior(ENV, {"prior": "intercept"}, ["lidar", "guidance", "self_v"])
