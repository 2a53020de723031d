"""Actor / critic builders: shapes, bounds, shared parameters, and the GRU's recurrent replay."""

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.data import Bounded, Composite
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from pursuit.config import ModelConfig
from pursuit.training.models import HIDDEN, make_actor, make_critic

N_AGENTS, OBS_DIM, STATE_DIM = 4, 50, 338


def action_spec():
    return Composite(agents=Composite(action=Bounded(-1.0, 1.0, shape=(N_AGENTS, 4)), shape=(N_AGENTS,)))


def model_cfg(**kw):
    small = {"actor_cells": [32], "critic_cells": [32]}
    return OmegaConf.merge(OmegaConf.structured(ModelConfig), {**small, **kw})


def obs_td(*batch):
    observation = torch.randn(*batch, N_AGENTS, OBS_DIM)
    agents = TensorDict({"observation": observation}, batch_size=[*batch, N_AGENTS])
    return TensorDict({"agents": agents, "state": torch.randn(*batch, STATE_DIM),
                       "is_init": torch.zeros(*batch, 1, dtype=torch.bool)}, batch_size=list(batch))


def test_mlp_actor_bounds_and_shared_parameters():
    torch.manual_seed(0)
    actor = make_actor(model_cfg(), OBS_DIM, N_AGENTS, action_spec())
    td = obs_td(64)
    td["agents", "observation"][:, 1] = td["agents", "observation"][:, 0]  # agent 1 sees what agent 0 sees
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        out = actor(td)
    action = out["agents", "action"]
    assert action.shape == (64, N_AGENTS, 4)
    assert action.abs().max() <= 1.0
    assert out["agents", "action_log_prob"].shape == (64, N_AGENTS)
    # one parameter set for every agent: the same observation gives the same action
    torch.testing.assert_close(action[:, 0], action[:, 1])
    assert not torch.allclose(action[:, 0], action[:, 2])


def test_critics_per_agent_values():
    torch.manual_seed(0)
    td = obs_td(8)
    local = make_critic(model_cfg(), "decentralised", OBS_DIM, STATE_DIM, N_AGENTS)
    central = make_critic(model_cfg(), "centralised", OBS_DIM, STATE_DIM, N_AGENTS)
    v_local = local(td.clone())["agents", "state_value"]
    v_central = central(td.clone())["agents", "state_value"]
    assert v_local.shape == v_central.shape == (8, N_AGENTS, 1)
    # the centralised critic reads only the state: changing observations leaves it unchanged
    td2 = td.clone()
    td2["agents", "observation"] = torch.randn_like(td2["agents", "observation"])
    torch.testing.assert_close(central(td2)["agents", "state_value"], v_central)
    assert not torch.allclose(local(td2)["agents", "state_value"], v_local)
    # one output per agent: agents that share one state still get values of their own
    assert v_central.std(dim=1).min() > 0


def test_gru_recurrent_mode_replays_stepwise_log_probs():
    """Log-probs of a collected [env, time] batch recomputed in recurrent mode (the loss's path) must
    equal those the step-by-step rollout produced, including across a mid-chunk reset."""
    torch.manual_seed(0)
    cfg = model_cfg(name="gru", gru_hidden=16)
    actor = make_actor(cfg, OBS_DIM, N_AGENTS, action_spec())
    n_envs, steps = 3, 6
    hidden = torch.zeros(n_envs, N_AGENTS, 1, 16)
    frames = []
    for t in range(steps):
        td = obs_td(n_envs)
        td["is_init"] = torch.tensor([[t == 0], [t in (0, 3)], [t == 0]])
        # the env's primer zeroes the stored state of a sub-env that was just reset
        td.set(HIDDEN, torch.where(td["is_init"][:, None, None], 0.0, hidden))
        td = actor(td)
        hidden = td[("next", *HIDDEN)]
        frames.append(td.exclude("next"))
    rollout = torch.stack(frames, dim=1)  # [env, time], as the collector lays it out
    stepwise = rollout["agents", "action_log_prob"].clone()
    replay = rollout.exclude(("agents", "action_log_prob"), ("agents", "loc"), ("agents", "scale"))
    with set_recurrent_mode(True):
        dist = actor.get_dist(replay)
    replayed = dist.log_prob(rollout["agents", "action"])
    torch.testing.assert_close(replayed, stepwise, atol=1e-4, rtol=1e-4)
    # and the hidden state matters: without the reset flag the reset env's log-probs differ
    replay_no_reset = replay.clone()
    replay_no_reset["is_init"][1, 3] = False
    with set_recurrent_mode(True):
        other = actor.get_dist(replay_no_reset).log_prob(rollout["agents", "action"])
    assert not torch.allclose(other[1, 3:], stepwise[1, 3:], atol=1e-4)


def test_init_std_sets_the_policy_scale_where_the_network_outputs_zero():
    """model.init_std is the Normal's std (before the tanh) when the MLP head outputs zeros."""
    for init_std in (0.4, 1.0):
        actor = make_actor(model_cfg(init_std=init_std), OBS_DIM, N_AGENTS, action_spec())
        with torch.no_grad():
            for p in actor.parameters():
                p.zero_()
        out = actor(obs_td(8))
        assert torch.allclose(out["agents", "scale"], torch.full((8, N_AGENTS, 4), init_std))


@pytest.mark.parametrize("form", ["action", "pre_tanh"])
def test_guidance_prior_flies_along_guidance_within_the_bounds(form):
    """A residual actor whose network outputs zero acts the prior's command: full speed along the
    guidance direction, scaled along it to the body-frame bounds (8, 4, 3 m/s), and a turn toward
    it. Hand-computed: g = (0.6, 0, 0.8) -> v = 8 g = (4.8, 0, 6.4) -> scale 3 / 6.4 -> (2.25, 0, 3)
    m/s -> (0.28125, 0, 1) of the bounds; g = (0, 1, 0) -> (0, 4, 0) m/s and yaw rate
    clip(2 * pi / 2) = 1; g = 0 -> no command. The action form is untrained (its last layer starts
    at zero) and flies the command itself; the pre_tanh form, zeroed, flies 0.95 of it."""
    from pursuit.training.models import GuidancePrior

    torch.manual_seed(0)
    prior = GuidancePrior(slice(41, 44), (8.0, 4.0, 3.0), yaw_gain=2.0)
    actor = make_actor(model_cfg(prior_form=form), OBS_DIM, N_AGENTS, action_spec(), prior=prior)
    if form == "pre_tanh":
        with torch.no_grad():
            for p in actor.parameters():
                p.zero_()
    td = obs_td(3)
    guidance = torch.tensor([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]])
    td["agents", "observation"][..., 41:44] = guidance.unsqueeze(1)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        action = actor(td)["agents", "action"]
    expected = torch.tensor([[0.28125, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    expected = expected * (0.95 if form == "pre_tanh" else 1.0)
    torch.testing.assert_close(action, expected.unsqueeze(1).expand(3, N_AGENTS, 4), atol=1e-5, rtol=0)


def test_residual_action_form_explores_the_configured_std_on_a_saturated_axis():
    """With the command at full scale on v_z (g straight up) and on yaw, the sampled action's
    std about its mean is model.explore_std in action units there as on every other axis: the
    noise is added after the squash. (The pre_tanh form's std there is ~0.1 of its scale.)"""
    from pursuit.training.models import GuidancePrior

    torch.manual_seed(0)
    prior = GuidancePrior(slice(41, 44), (8.0, 4.0, 3.0), yaw_gain=2.0)
    actor = make_actor(model_cfg(explore_std=0.3), OBS_DIM, N_AGENTS, action_spec(), prior=prior)
    td = obs_td(20000)
    td["agents", "observation"][..., 41:44] = torch.tensor([-0.6, 0.0, 0.8])  # behind and up
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        out = actor(td)
    command = prior.command(td["agents", "observation"])
    assert (command[..., 2] == 1.0).all() and (command[..., 3].abs() == 1.0).all()  # saturated
    noise = out["agents", "action"] - command
    torch.testing.assert_close(noise.std(dim=(0, 1)), torch.full((4,), 0.3), atol=0.01, rtol=0)
    torch.testing.assert_close(noise.mean(dim=(0, 1)), torch.zeros(4), atol=0.01, rtol=0)


def test_a_learned_std_starts_at_explore_std_moves_with_its_gradient_and_stops_at_its_floor():
    """model.min_std > 0: one log-std per axis, a parameter of the actor, starting at
    explore_std; a gradient step that lowers the log-likelihood of wide samples shrinks it, and
    the std handed to the distribution never goes under min_std."""
    from pursuit.training.models import GuidancePrior

    torch.manual_seed(0)
    prior = GuidancePrior(slice(41, 44), (8.0, 4.0, 3.0), yaw_gain=2.0)
    cfg = model_cfg(explore_std=0.2, min_std=0.05)
    actor = make_actor(cfg, OBS_DIM, N_AGENTS, action_spec(), prior=prior)
    log_std = [p for n, p in actor.named_parameters() if n.endswith("log_std")]
    assert len(log_std) == 1 and log_std[0].shape == (4,)
    td = obs_td(256)
    out = actor(td.clone())
    torch.testing.assert_close(out["agents", "scale"], torch.full((256, N_AGENTS, 4), 0.2))
    # samples right at the mean: their likelihood rises as the std shrinks
    dist = actor.get_dist(td.clone())
    (-dist.log_prob(out["agents", "loc"].detach()).mean()).backward()
    assert (log_std[0].grad > 0).all()  # descending the loss lowers the log-std
    with torch.no_grad():
        log_std[0].fill_(-10.0)
    assert torch.equal(actor(td.clone())["agents", "scale"], torch.full((256, N_AGENTS, 4), 0.05))
    constant = make_actor(model_cfg(explore_std=0.2), OBS_DIM, N_AGENTS, action_spec(), prior=prior)
    assert not any(n.endswith("log_std") for n, _ in constant.named_parameters())


def test_the_clipped_likelihood_is_the_censored_normal_of_the_executed_action():
    """models.ClippedNormal (model.action_likelihood=clipped): samples are clipped to [-1, 1], a
    sample at a bound carries the Normal's mass beyond it, an interior one the Normal's density
    (scipy's norm as the reference); on a saturated axis half the samples sit at the bound."""
    from scipy import stats

    from pursuit.training.models import ClippedNormal

    loc = torch.tensor([0.5, 1.0, -2.0, 0.0, 0.93], dtype=torch.float64)
    scale = torch.tensor([0.2, 0.2, 0.2, 0.3, 0.05], dtype=torch.float64)
    dist = ClippedNormal(loc, scale)
    value = torch.tensor([0.41, 1.0, -1.0, -0.2, 1.0], dtype=torch.float64)
    want = (stats.norm.logpdf(0.41, 0.5, 0.2) + stats.norm.logsf(1.0, 1.0, 0.2)
            + stats.norm.logcdf(-1.0, -2.0, 0.2) + stats.norm.logpdf(-0.2, 0.0, 0.3)
            + stats.norm.logsf(1.0, 0.93, 0.05))
    assert float(dist.log_prob(value)) == pytest.approx(want, abs=1e-9)
    torch.manual_seed(0)
    draws = ClippedNormal(torch.full((40000, 4), 1.0), torch.full((40000, 4), 0.2)).sample()
    assert draws.max() == 1.0 and float((draws == 1.0).double().mean()) == pytest.approx(0.5, abs=0.01)
    assert torch.equal(ClippedNormal(loc, scale).deterministic_sample, loc.clamp(-1, 1))
