"""The trainer's GAE: torchrl's shifted single critic call gives the two-call advantages, and the
samples it cannot place are marked for the loss to mask.

Reference: the same ``MultiAgentGAE`` with ``shifted=False``, which runs the critic on the root
and on ``"next"`` separately and so makes no assumption about the rollout layout.
"""

import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.objectives import ValueEstimators

from pursuit.training.builders import one_collected_batch
from pursuit.training.logging_utils import update_metrics
from pursuit.training.train import CONF_DIR, SHIFTED_VALID, make_update, train_keys_of


def collected_batch(max_steps: int):
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=["+experiment=tiny", f"env.max_steps={max_steps}", "seed=0",
                                           "train.num_envs=16", "train.rollout_steps=32"])
    _, _, loss, data = one_collected_batch(cfg, advantages=False)
    return cfg, loss, data


def shifted_advantages(loss, data):
    """The trainer's call: the estimator make_loss configured, without params."""
    out = data.clone()
    with torch.no_grad():
        loss.value_estimator(out)
    return out


def reference_advantages(cfg, loss, data):
    """Two critic calls, root and "next" (replaces the loss's estimator)."""
    loss.make_value_estimator(ValueEstimators.MAGAE, gamma=cfg.algorithm.gamma, lmbda=cfg.algorithm.lmbda)
    out = data.clone()
    with torch.no_grad():
        loss.value_estimator(out, params=loss.critic_network_params,
                             target_params=loss.target_critic_network_params)
    return out


def test_shifted_gae_equals_two_call_gae_across_resets():
    # 20-step episodes in 32-step rollouts: every sub-env has one timeout inside the batch, the
    # most a 3000-step episode can put in a rollout.
    cfg, loss, data = collected_batch(max_steps=20)
    assert data["next", "truncated"].any(-2).all(), "every sub-env should time out in the batch"
    fast = shifted_advantages(loss, data)
    reference = reference_advantages(cfg, loss, data)
    assert fast[SHIFTED_VALID].all()
    torch.testing.assert_close(fast["advantage"], reference["advantage"])
    torch.testing.assert_close(fast["value_target"], reference["value_target"])


def test_unplaceable_samples_are_marked_and_reach_the_loss():
    # 8-step episodes: four timeouts per 32-step rollout, more than the shifted budget holds; the
    # displaced tail is marked invalid, and the trainer stores the mask for the loss.
    cfg, loss, data = collected_batch(max_steps=8)
    fast = shifted_advantages(loss, data)
    valid = fast[SHIFTED_VALID]
    assert not valid.all()
    reference = reference_advantages(cfg, loss, data)
    # Kept samples have exact values (their advantages bootstrap at the cut, as at a timeout).
    value = ("agents", "state_value")
    torch.testing.assert_close(fast[value][valid], reference[value][valid])
    assert SHIFTED_VALID in train_keys_of(loss)


class _GradRecorder(torch.optim.SGD):
    """An SGD at lr 0 that records the gradients it is stepped with."""

    def __init__(self, params):
        super().__init__(params, lr=0.0)
        self.seen = None

    def step(self, closure=None):
        params = [p for g in self.param_groups for p in g["params"]]
        self.seen = [p.grad.clone() if p.grad is not None else None for p in params]
        return super().step(closure)


def test_actor_and_critic_gradients_are_clipped_apart():
    """make_update (the trainer's step) clips each network's gradient to max_grad_norm on its own:
    with a clip between the two networks' norms, the larger one is scaled to the clip and the
    smaller passes untouched. One clip over both would scale the smaller one down too."""
    cfg, loss, data = collected_batch(max_steps=20)
    data = shifted_advantages(loss, data)
    batch = data.select(*train_keys_of(loss), strict=False).reshape(-1)[:256]
    groups = {"actor": list(loss.actor_network_params.values(True, True)),
              "critic": list(loss.critic_network_params.values(True, True))}

    def norm(grads):
        return float(torch.linalg.vector_norm(torch.stack([g.norm() for g in grads])))

    # Unclipped reference gradients, network by network.
    loss.zero_grad()
    torch.manual_seed(1)  # the TanhNormal's entropy is estimated from samples
    vals = loss(batch)
    sum(vals[k] for k in ("loss_objective", "loss_critic", "loss_entropy")).backward()
    reference = {name: [p.grad.clone() for p in ps] for name, ps in groups.items()}
    loss.zero_grad()
    ref_norm = {name: norm(g) for name, g in reference.items()}
    big, small = sorted(ref_norm, key=ref_norm.get, reverse=True)
    assert ref_norm[big] > 1.2 * ref_norm[small]
    clip = (ref_norm[big] * ref_norm[small]) ** 0.5
    optim = _GradRecorder(loss.parameters())
    torch.manual_seed(1)
    out = make_update(loss, optim, clip)(batch)
    assert float(out["grad_norm"]) == pytest.approx(ref_norm["actor"], rel=1e-4)
    assert float(out["critic_grad_norm"]) == pytest.approx(ref_norm["critic"], rel=1e-4)
    seen = dict(zip([id(p) for g in optim.param_groups for p in g["params"]], optim.seen))
    stepped = {name: [seen[id(p)] for p in ps] for name, ps in groups.items()}
    assert norm(stepped[big]) == pytest.approx(clip, rel=1e-4)
    for got, want in zip(stepped[small], reference[small]):
        torch.testing.assert_close(got, want)


def test_a_step_with_non_finite_gradients_is_skipped_and_the_parameters_kept():
    """One sample whose stored log-probability is far below the policy's (the collecting policy
    put little mass where the action fell, as a residual near its braking's discontinuity does)
    overflows the PPO ratio to inf; clipped, that step turned every parameter into NaN. The
    trainer's step skips it: no optimiser step, Adam's moments and the parameters unchanged. The
    next finite minibatch steps as usual."""
    cfg, loss, data = collected_batch(max_steps=20)
    data = shifted_advantages(loss, data)
    batch = data.select(*train_keys_of(loss), strict=False).reshape(-1)[:256]
    log_prob_key = loss.tensor_keys.sample_log_prob
    poisoned = batch.clone()
    poisoned.get(log_prob_key)[0] = -1e4  # exp(log pi - log pi_old) = inf in float32
    poisoned.get(loss.tensor_keys.advantage)[0] = -1.0  # PPO's min then takes the unclipped ratio
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    before = [p.detach().clone() for p in loss.parameters()]
    out = make_update(loss, optim, 1.0)(poisoned)
    assert float(out["skipped"]) == 1.0 and not torch.isfinite(out["grad_norm"])
    assert all(torch.equal(a, p) for a, p in zip(before, loss.parameters())), "a skipped step moved one"
    assert not optim.state, "Adam took the skipped step into its moments"
    out = make_update(loss, optim, 1.0)(batch)
    assert float(out["skipped"]) == 0.0 and torch.isfinite(out["grad_norm"])
    assert all(torch.isfinite(p).all() for p in loss.parameters())
    assert any(not torch.equal(a, p) for a, p in zip(before, loss.parameters())), "a finite step must step"
    # the batch's logged means leave the skipped step out and count it
    skipped = make_update(loss, optim, 1.0)(poisoned)
    logged = update_metrics([skipped, out], planned_steps=4)
    assert logged["train/skipped_steps"] == 1.0 and logged["train/update_fraction"] == 0.5
    assert logged["train/grad_norm"] == pytest.approx(float(out["grad_norm"]))
    assert math.isfinite(logged["train/loss_objective"]) and "train/skipped" not in logged
