"""model.fast_tanh: tanh as 2 * sigmoid(2x) - 1 is torch.tanh within its stated rounding, in value
and gradient, under vmap, and in the PPO update (same losses and gradients on a fixed batch);
checkpoints from before it keep torch.tanh."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from test_train import make_cfg
from torch import nn
from torchrl.modules import MultiAgentMLP

from pursuit.training.activations import FastTanh, fast_tanh
from pursuit.training.builders import (
    config_from_yaml,
    make_critic,
    make_loss,
    make_policy,
    one_collected_batch,
)
from pursuit.training.train import LOSS_KEYS

ATOL = 2.4e-7  # the module's stated bound: sigmoid's ulp near 1 (6e-8), doubled, plus the shift
REPO = Path(__file__).resolve().parents[1]

finite_floats = st.floats(-1e4, 1e4, width=32, allow_nan=False)


@given(arrays(np.float32, st.integers(1, 64), elements=finite_floats))
def test_fast_tanh_is_tanh_within_its_rounding(values):
    x = torch.from_numpy(values)
    exact = torch.tanh(x.double())  # the reference, in double: torch.tanh's float32 also rounds
    assert (fast_tanh(x).double() - exact).abs().max() <= ATOL
    assert fast_tanh(x).abs().max() <= 1.0


def test_fast_tanh_keeps_the_limits_and_nan():
    x = torch.tensor([float("inf"), -float("inf"), float("nan"), 0.0, 40.0, -40.0, 1e30, -1e30])
    out = fast_tanh(x)
    assert out[[0, 4, 6]].tolist() == [1.0, 1.0, 1.0] and out[[1, 5, 7]].tolist() == [-1.0, -1.0, -1.0]
    assert torch.isnan(out[2]) and out[3] == 0.0
    assert not torch.isnan(fast_tanh(torch.tensor([3.0e38]))).any()  # 2x overflows to inf: sigmoid 1


@given(arrays(np.float32, st.integers(1, 64), elements=st.floats(-20, 20, width=32)))
def test_fast_tanh_gradient_is_tanhs(values):
    """d/dx = 1 - y**2 from its own output, so it differs from torch's by at most 2|y| * ATOL."""
    x_fast = torch.from_numpy(values).requires_grad_()
    x_ref = x_fast.detach().clone().requires_grad_()
    upstream = torch.linspace(-2, 2, len(values))
    fast_tanh(x_fast).backward(upstream)
    torch.tanh(x_ref).backward(upstream)
    assert (x_fast.grad - x_ref.grad).abs().max() <= 2 * ATOL * upstream.abs().max() + 1e-7


def test_fast_tanh_runs_under_vmap_and_in_a_multi_agent_mlp():
    """torchrl's MultiAgentMLP without shared parameters runs its agents with torch.func.vmap."""
    x = torch.randn(5, 3, 7)
    assert torch.allclose(torch.func.vmap(fast_tanh)(x), torch.tanh(x), atol=ATOL, rtol=0)
    torch.manual_seed(0)
    ref = MultiAgentMLP(7, 2, n_agents=3, centralized=False, share_params=False, num_cells=[16],
                        activation_class=nn.Tanh)
    torch.manual_seed(0)
    fast = MultiAgentMLP(7, 2, n_agents=3, centralized=False, share_params=False, num_cells=[16],
                         activation_class=FastTanh)
    out_ref, out_fast = ref(x), fast(x)
    assert torch.allclose(out_fast, out_ref, atol=1e-6, rtol=0) and not torch.equal(out_fast, out_ref)
    out_fast.square().sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in fast.parameters())


def tanh_modules(loss) -> tuple[int, int]:
    """(FastTanh, nn.Tanh) modules in the loss's actor and critic."""
    kinds = [type(m) for net in (loss.actor_network, loss.critic_network) for m in net.modules()]
    return kinds.count(FastTanh), kinds.count(nn.Tanh)


def losses_and_grads(loss, batch):
    loss.zero_grad()
    torch.manual_seed(0)  # the TanhNormal's entropy is estimated from a sample: the same draw
    values = loss(batch.clone())
    sum(values[k] for k in LOSS_KEYS).backward()
    grads = torch.cat([p.grad.flatten() for p in loss.parameters() if p.grad is not None])
    return {k: float(values[k].detach()) for k in LOSS_KEYS}, grads


@pytest.mark.parametrize("experiment", [["algorithm=mappo", "algorithm.critic=centralised"],
                                        ["model.guidance_prior=true", "model.explore_std=0.05"]])
def test_fast_tanh_update_gives_the_reference_losses_and_gradients_on_a_fixed_batch(experiment):
    """The PPO losses of one collected batch through the same weights, torch.tanh against the fast
    tanh. Tolerance: each loss within 1e-5 relative plus 1e-6 absolute (the objective is near 0
    at the collecting weights), every gradient entry within 1e-5 of the gradient's largest entry
    (measured 2026-12-24: 1.7e-7 and 1.8e-7 of it): the activations differ by <= 2.4e-7."""
    ref_cfg = make_cfg("train.num_envs=16", "train.rollout_steps=32", "model.fast_tanh=false", *experiment)
    fast_cfg = make_cfg("train.num_envs=16", "train.rollout_steps=32", "model.fast_tanh=true", *experiment)
    env, _, ref_loss, batch = one_collected_batch(ref_cfg)
    fast_loss = make_loss(fast_cfg, make_policy(fast_cfg, env), make_critic(fast_cfg, env))
    fast_loss.load_state_dict(ref_loss.state_dict())
    assert tanh_modules(ref_loss) == (0, 4) and tanh_modules(fast_loss) == (4, 0)  # actor 2, critic 2
    batch = batch.reshape(-1)
    ref, ref_grad = losses_and_grads(ref_loss, batch)
    fast, fast_grad = losses_and_grads(fast_loss, batch)
    assert ref_grad.abs().max() > 0
    assert not torch.equal(ref_grad, fast_grad)  # the fast tanh did run
    for key in ref:
        assert fast[key] == pytest.approx(ref[key], rel=1e-5, abs=1e-6), key
    assert (fast_grad - ref_grad).abs().max() <= 1e-5 * ref_grad.abs().max()


def test_a_checkpoint_from_before_the_fast_tanh_keeps_torch_tanh():
    """Its stored config has no model.fast_tanh; it loads as false, so it acts as it was trained."""
    stored = config_from_yaml((REPO / "models" / "ours_lite_s0" / "config.yaml").read_text())
    assert "fast_tanh" not in (REPO / "models" / "ours_lite_s0" / "config.yaml").read_text()
    assert stored.model.fast_tanh is False
    assert make_cfg().model.fast_tanh is True  # new runs take the fast one


def test_fast_tanh_is_the_same_with_and_without_a_graph_and_exports_as_tanh():
    """The collector's no-grad forward takes the same ops as the update's; a traced (exported)
    actor holds the standard aten::tanh."""
    x = torch.randn(64, 8)
    with torch.no_grad():
        inference = fast_tanh(x)
    assert torch.equal(inference, fast_tanh(x.clone().requires_grad_()).detach())
    traced = torch.jit.trace(FastTanh(), (x,))
    assert "aten::tanh" in str(traced.graph) and "sigmoid" not in str(traced.graph)
    assert torch.equal(traced(x), torch.tanh(x))
