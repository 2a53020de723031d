"""GUIDANCE (pursuit.baselines.guidance): the residual actor's prior flown alone, as a scripted policy.
It must act as a residual actor whose network outputs zero acts, and evaluate like any baseline."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from test_evaluate import compose_eval  # tests/ is on sys.path (pytest's rootdir)
from test_train_models import N_AGENTS, OBS_DIM, action_spec, model_cfg, obs_td
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.baselines.guidance import make_guidance_policy
from pursuit.env.config import EnvConfig
from pursuit.env.layout import PROFILES
from pursuit.evaluation import metrics
from pursuit.evaluation.evaluate import evaluate_suite
from pursuit.evaluation.policies import scripted_source
from pursuit.training.models import GuidancePrior, make_actor

ENV = OmegaConf.structured(EnvConfig)


@pytest.mark.parametrize("yaw_gain", [0.0, 2.0])
def test_commands_are_the_hand_computed_prior(yaw_gain):
    """g = (0.6, 0, 0.8) -> 8 g = (4.8, 0, 6.4) m/s, scaled to the 3 m/s v_z bound -> (0.28125, 0, 1)
    of the bounds; g = (0, 1, 0) -> (0, 1, 0) and, at the yaw gain of the runs before 2026-12-22, a
    full-rate turn (the default holds the heading); g = 0 -> no command."""
    policy = make_guidance_policy(ENV, PROFILES["lite"], {"prior_yaw_gain": yaw_gain, "prior_brake": False})
    td = obs_td(3)
    td["agents", "observation"][..., 41:44] = torch.tensor(
        [[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]
    ).unsqueeze(1)
    action = policy(td)["agents", "action"]
    turn = min(yaw_gain, 1.0)
    expected = torch.tensor([[0.28125, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, turn], [0.0, 0.0, 0.0, 0.0]])
    torch.testing.assert_close(action, expected.unsqueeze(1).expand(3, N_AGENTS, 4), atol=1e-5, rtol=0)


def test_the_default_prior_holds_its_heading_and_old_checkpoints_keep_their_turn():
    """GUIDANCE (the scripted row, built from the config's defaults) commands no yaw rate whatever
    the guidance's azimuth; a checkpoint's stored config of before 2026-12-22 keeps its 2.0."""
    from pursuit.baselines.registry import SCRIPTED
    from pursuit.evaluation.policies import scripted_config

    cfg = scripted_config("guidance", "lite")
    assert cfg.model.prior_yaw_gain == 0.0
    policy = SCRIPTED["guidance"].make(None, ENV, cfg)
    td = obs_td(64)
    guidance = torch.nn.functional.normalize(torch.randn(64, N_AGENTS, 3), dim=-1)
    td["agents", "observation"][..., 41:44] = guidance
    td["agents", "observation"][..., 0:26] = 1.0  # open space: the braking leaves the command
    action = policy(td)["agents", "action"]
    assert torch.equal(action[..., 3], torch.zeros(64, N_AGENTS)) and action[..., :3].abs().amax() > 0.5
    stored = OmegaConf.load(Path(__file__).parents[1] / "tests/data/config_2026-12-21_gru.yaml")
    assert stored.model.prior_yaw_gain == 2.0


@pytest.mark.parametrize("yaw_gain", [0.0, 2.0])
def test_it_is_the_greedy_action_of_an_untrained_residual_actor(yaw_gain):
    """As built, before any training step (the action form's head starts at zero), for random
    observations: exactly GUIDANCE, so a run starts from the scripted row it is read against."""
    torch.manual_seed(0)
    prior = GuidancePrior(slice(41, 44), tuple(ENV.max_speed), yaw_gain=yaw_gain)
    actor = make_actor(model_cfg(), OBS_DIM, N_AGENTS, action_spec(), prior=prior)
    td = obs_td(64)
    guidance = torch.nn.functional.normalize(torch.randn(64, N_AGENTS, 3), dim=-1)
    td["agents", "observation"][..., 41:44] = guidance
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        residual = actor(td.clone())["agents", "action"]
    bare = {"prior_yaw_gain": yaw_gain, "prior_brake": False}
    follower = make_guidance_policy(ENV, PROFILES["lite"], bare)(td.clone())["agents", "action"]
    torch.testing.assert_close(follower, residual, atol=0, rtol=0)
    assert follower.abs().amax() > 0.5  # the commands are not all zero


def test_a_profile_without_guidance_is_refused():
    with pytest.raises(ValueError, match="needs the guidance block"):
        make_guidance_policy(ENV, ["lidar", "self_v", "self_a"])


# INTERCEPT: baselines/intercept.py; APF+PN+G LITE: baselines/apf_pn_prior.py
@pytest.mark.parametrize("name", ["guidance", "intercept", "apf_pn_g_lite"])
def test_it_evaluates_as_a_scripted_baseline(tmp_path, name):
    cfg = compose_eval("suite=main", f"baseline={name}")
    source = scripted_source(name)
    assert (source.method, source.profile) == (name, "lite")
    evaluate_suite(source, cfg.suite, tmp_path, episodes=8, seeds=[0],
                   env_overrides={"map": "tiny", "stage": 1, "max_steps": 160}, stats={"n_boot": 20})
    table = metrics.read_csv(tmp_path / "episodes.csv")
    assert len(table["outcome"]) == 8
    assert (table["method"] == name).all()


def test_the_turning_guidance_of_before_is_one_override():
    """pursuit-eval baseline=guidance baseline.prior_yaw_gain=2 is GUIDANCE as it was until
    2026-12-21 (its rows of record); the override is refused for another baseline."""
    from pursuit.evaluation.config import EvalConfigError
    from pursuit.evaluation.eval import _source

    source = _source(compose_eval("suite=main", "baseline=guidance", "baseline.prior_yaw_gain=2"))
    assert source.config.model.prior_yaw_gain == 2.0 and source.meta["prior_yaw_gain"] == 2.0
    td = obs_td(1)
    td["agents", "observation"][..., 41:44] = torch.tensor([0.0, 1.0, 0.0])
    assert torch.equal(source.make_policy(None, ENV)(td)["agents", "action"][..., 3], torch.ones(1, N_AGENTS))
    with pytest.raises(EvalConfigError, match="baseline=guidance"):
        _source(compose_eval("suite=main", "baseline=apf_pn", "baseline.prior_yaw_gain=2"))
