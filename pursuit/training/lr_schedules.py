"""Learning-rate multipliers for ``torch.optim.lr_scheduler.LambdaLR``, one per ``train.lr_schedule``."""

from __future__ import annotations

import numpy as np
import torch


class KLAdaptiveFactor:
    """``lr_schedule=adaptive``: the lr multiplier follows the policy's KL per batch, the rule of
    rsl_rl's PPO (legged_gym): x1.5 after a batch whose mean approximate KL was under half of
    ``desired_kl``, /1.5 after one over twice it, the lr kept in [1e-5, 1e-2]. An object, not a
    lambda, so that ``LambdaLR.state_dict`` saves its factor and a resume continues it."""

    def __init__(self, desired_kl: float, lr: float, min_lr: float = 1e-5, max_lr: float = 1e-2):
        self.desired_kl, self.factor = float(desired_kl), 1.0
        self.bounds = (min(1.0, min_lr / lr), max(1.0, max_lr / lr))

    def __call__(self, iteration: int) -> float:
        return self.factor

    def update(self, kl: float) -> None:
        if kl > 2.0 * self.desired_kl:
            self.factor /= 1.5
        elif kl < 0.5 * self.desired_kl:
            self.factor *= 1.5
        self.factor = min(max(self.factor, self.bounds[0]), self.bounds[1])


def lr_factor(train_cfg, n_iterations: int):
    """The learning-rate multiplier per iteration for ``torch.optim.lr_scheduler.LambdaLR``."""
    if train_cfg.lr_schedule == "adaptive":
        return KLAdaptiveFactor(train_cfg.desired_kl, train_cfg.lr)
    final = train_cfg.lr_final_fraction
    if train_cfg.lr_schedule == "linear":
        return lambda it: 1.0 - (1.0 - final) * min(it / n_iterations, 1.0)
    if train_cfg.lr_schedule == "cosine":
        return lambda it: final + (1.0 - final) * 0.5 * (1.0 + np.cos(np.pi * min(it / n_iterations, 1.0)))
    return lambda it: 1.0


def step_schedule(scheduler, training_tds: list) -> None:
    """Advance the schedule one batch; the adaptive rule first reads the batch's mean KL, by its
    magnitude as the KL bound does (train.ppo_epochs): torchrl's kl_approx is the k1 estimate
    mean(log pi_old - log pi), which a batch that moved its policy little can draw below zero,
    and a signed mean read a small negative draw as "far under desired_kl" and raised the lr (it
    did so from 2026-12-21 until 2026-12-22)."""
    factor = scheduler.lr_lambdas[0]
    if isinstance(factor, KLAdaptiveFactor):
        kls = [t["kl_approx"] for t in training_tds if not float(t["skipped"])]  # the steps taken
        if kls:
            factor.update(abs(float(torch.stack(kls).mean())))
    scheduler.step()


def restore_schedule(scheduler, optim, state: dict, lr: float) -> None:
    """Load a checkpoint's schedule position (and the adaptive rule's state) with ``lr`` as its
    base: the optimiser's and the schedule's saved lr would win over ``train.lr``, and the run's
    config would then claim an lr it does not use. The current lr is that base at the restored
    position; it is read from the optimiser (`current_lr`), not from the scheduler's cache."""
    scheduler.load_state_dict(state)
    scheduler.base_lrs = [float(lr)] * len(optim.param_groups)
    factor = scheduler.lr_lambdas[0](scheduler.last_epoch)
    for group in optim.param_groups:
        group["initial_lr"] = float(lr)
        group["lr"] = float(lr) * factor


def current_lr(optim) -> float:
    return float(optim.param_groups[0]["lr"])
