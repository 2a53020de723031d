"""Potential-based shaping from the geodesic distance (env.reward.lambda_shape): F = gamma Phi(s')
- Phi(s) with Phi = -lambda x the planner's geodesic metres to the evader. Checked by hand and by
value over whole episodes: its discounted sum telescopes to gamma^T Phi(s_T) - Phi(s_0)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from test_env import make_env

from pursuit.env.reward import potential_shaping

GAMMA = 0.97
LAMBDA = 0.1


def test_the_shaping_term_by_hand():
    """Phi(s) = -3, Phi(s') = -2: F = 0.97 x -2 + 3 = 1.06; terminated: Phi(s') = 0, F = 3; a
    pursuer not alive at s gets 0."""
    phi_prev = torch.tensor([[-3.0, -3.0]])
    phi = torch.tensor([[-2.0, -2.0]])
    alive = torch.tensor([[True, False]])
    live = potential_shaping(phi_prev, phi, torch.tensor([False]), alive, GAMMA)
    torch.testing.assert_close(live, torch.tensor([[GAMMA * -2.0 + 3.0, 0.0]]))
    end = potential_shaping(phi_prev, phi, torch.tensor([True]), alive, GAMMA)
    torch.testing.assert_close(end, torch.tensor([[3.0, 0.0]]))


def _phi(env, state, per: str) -> torch.Tensor:
    """Phi [E, N] from the planner directly (the test's reference, not Game.potential)."""
    d = env.game.planner.distance(state.pos, state.evader_pos.unsqueeze(-2).expand_as(state.pos))
    cap = float(env.game.tables.extent.sum())
    d = d.nan_to_num(posinf=cap).clamp(max=cap)
    if per == "nearest":
        d = d.amin(-1, keepdim=True).expand_as(d)
    return -LAMBDA * d


@pytest.mark.parametrize("per", ["own", "nearest"])
def test_an_episodes_discounted_shaping_telescopes(per):
    """Over each sub-env's first episode under random actions: sum_t gamma^t F_t equals
    gamma^T Phi(s_T) - Phi(s_0), with Phi(s_T) = 0 where the episode terminated (capture or crash)
    and the true Phi where it was cut by the time limit."""
    env = make_env(8, stage=1, max_steps=60, shaping_potential=per, reward={"lambda_shape": LAMBDA})
    env.game.shaping_gamma = GAMMA
    env.set_seed(3)
    gen = torch.Generator().manual_seed(3)
    td = env.reset()
    phi0 = _phi(env, env.state, per)
    total = torch.zeros(8, 4)
    discount = torch.ones(8, 1)
    live = torch.ones(8, dtype=torch.bool)
    end_phi = torch.zeros(8, 4)
    for _ in range(60):
        td.set(("agents", "action"), torch.rand(8, 4, 4, generator=gen) * 2 - 1)
        td = env.step(td)
        shaped = td.get(("next", "agents", "info", "r_shape")).squeeze(-1)
        total += torch.where(live.unsqueeze(-1), discount * shaped, 0.0)
        terminated = td.get(("next", "terminated")).reshape(-1)
        done = td.get(("next", "done")).reshape(-1)
        discount = discount * GAMMA
        phi = torch.where(terminated.unsqueeze(-1), 0.0, _phi(env, env.state, per))
        end_phi = torch.where((live & done).unsqueeze(-1), discount * phi, end_phi)
        live = live & ~done
        if not bool(live.any()):
            break
        td = env.step_mdp(td) if hasattr(env, "step_mdp") else td.get("next")
    assert not bool(live.any())
    torch.testing.assert_close(total, end_phi - phi0, atol=1e-4, rtol=1e-5)
    assert total.abs().amax() > 0.01  # the term is there
    if per == "nearest":
        assert torch.equal(total, total[:, :1].expand_as(total))


def test_no_shaping_by_default():
    env = make_env(4)
    env.set_seed(0)
    td = env.reset()
    td.set(("agents", "action"), torch.zeros(4, 4, 4))
    out = env.step(td)
    assert torch.equal(out.get(("next", "agents", "info", "r_shape")), torch.zeros(4, 4, 1))
    assert isinstance(out, TensorDict)
