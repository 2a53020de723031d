"""``ActionDelay``: the env applies the action the policy chose k steps earlier (SPEC §9)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.envs.transforms import Transform

from pursuit.transforms._channels import (
    ACTION_KEY,
    PARTIAL_STEP_KEY,
    RESET_KEY,
    TransformConfigError,
    rows_mask,
)


class ActionDelay(Transform):
    """Delay the actions the base env receives by ``steps`` env steps.

    The action applied at step t of an episode is the one chosen at t - k; for t < k it is the
    neutral action 0 (in the [-1, 1] action scale: zero velocity and zero yaw rate, since the
    bounds are symmetric). The rollout keeps the chosen action under ``("agents", "action")``
    (torchrl's inverse path works on a copy), so PPO trains on what the policy chose.

    State: a ring buffer [sub-env, k, *action shape] with a write head per sub-env. A (partial)
    reset refills the rows it resets with the neutral action; a partial step (torchrl's ``"_step"``
    mask) advances only the sub-envs that step. ``steps=0`` is the identity. Env-only: calling
    ``inv`` from a replay buffer would push into the ring.
    """

    # Buffers with one row per sub-env (dim 0): what evaluation's compaction slices.
    per_env_buffers = ("ring", "head")

    def __init__(self, steps: int, action_key=ACTION_KEY):
        if isinstance(steps, bool) or int(steps) != steps or int(steps) < 0:
            raise TransformConfigError(f"delay steps must be an integer >= 0, got {steps}")
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.steps = int(steps)
        self.action_key = action_key
        self.register_buffer("ring", None, persistent=False)  # [N, k, *A] the k most recent chosen actions
        self.register_buffer("head", None, persistent=False)  # long [N], the slot read then written next

    def _ring_for(self, flat_action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n, shape = flat_action.shape[0], flat_action.shape[1:]
        ring = self.ring
        if ring is None or ring.shape[0] != n or ring.shape[2:] != shape or ring.dtype != flat_action.dtype:
            self.ring = torch.zeros(
                (n, self.steps, *shape), dtype=flat_action.dtype, device=flat_action.device
            )
            self.head = torch.zeros(n, dtype=torch.long, device=flat_action.device)
        elif ring.device != flat_action.device:
            self.ring = ring.to(flat_action.device)
            self.head = self.head.to(flat_action.device)
        return self.ring, self.head

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self.steps == 0:
            return tensordict
        action = tensordict.get(self.action_key, None)
        if action is None:
            if self.missing_tolerance:
                return tensordict
            raise KeyError(f"ActionDelay: no {self.action_key} in the tensordict given to step")
        batch_shape = tensordict.batch_size
        n = math.prod(batch_shape)
        flat = action.reshape(n, *action.shape[len(batch_shape) :])
        ring, head = self._ring_for(flat)
        stepping = rows_mask(tensordict.get(PARTIAL_STEP_KEY, None), batch_shape, flat.device).reshape(n)
        slot = head.view(n, 1, *([1] * (flat.ndim - 1))).expand(n, 1, *flat.shape[1:])
        applied = ring.gather(1, slot).squeeze(1)
        written = torch.where(stepping.view(n, *([1] * (flat.ndim - 1))), flat, applied)
        ring.scatter_(1, slot, written.unsqueeze(1))
        self.head = torch.where(stepping, (head + 1) % self.steps, head)
        tensordict.set(self.action_key, applied.reshape(action.shape))
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if self.steps == 0 or self.ring is None:
            return tensordict_reset  # the ring is created neutral on the first step
        batch_shape = tensordict_reset.batch_size
        n = math.prod(batch_shape)
        if self.ring.shape[0] != n:
            self.ring = None
            return tensordict_reset
        flags = tensordict.get(RESET_KEY, None) if tensordict is not None else None
        reset = rows_mask(flags, batch_shape, self.ring.device).reshape(n)
        self.ring.masked_fill_(reset.view(n, *([1] * (self.ring.ndim - 1))), 0)
        return tensordict_reset

    def clone(self):
        # torchrl's clone shares buffers and this one is written in place: the copy starts empty.
        copy = super().clone()
        copy.ring = None
        copy.head = None
        return copy

    def __repr__(self) -> str:
        return f"ActionDelay(steps={self.steps})"
