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
    per_env_buffers = ("ring", "head", "delay_rows")

    def __init__(self, steps: int, action_key=ACTION_KEY):
        if isinstance(steps, bool) or int(steps) != steps or int(steps) < 0:
            raise TransformConfigError(f"delay steps must be an integer >= 0, got {steps}")
        super().__init__(in_keys=[], out_keys=[], in_keys_inv=[action_key], out_keys_inv=[action_key])
        self.steps = int(steps)
        self.action_key = action_key
        self.register_buffer("ring", None, persistent=False)  # [N, k, *A] the k most recent chosen actions
        self.register_buffer("head", None, persistent=False)  # long [N], the slot read then written next
        # long [N]: each sub-env's own delay in 0..steps (set_sub_env_delay), None: `steps` for all.
        self.register_buffer("delay_rows", None, persistent=False)

    def set_sub_env_delay(self, delay_rows: torch.Tensor | None) -> None:
        """Give each sub-env its own delay (long [E], each in 0..`steps`; None: `steps` for all), so
        the settings of a delay sweep share one batch (`pursuit.evaluation.evaluate`, packing). The ring keeps
        `steps` actions for every sub-env; a sub-env with delay d reads the one chosen d steps ago."""
        if delay_rows is not None:
            delay_rows = torch.as_tensor(delay_rows)
            if (
                delay_rows.ndim != 1
                or delay_rows.is_floating_point()
                or not bool(((delay_rows >= 0) & (delay_rows <= self.steps)).all())
            ):
                raise TransformConfigError(
                    f"per-sub-env delays must be a 1-D integer tensor in 0..{self.steps} (the transform's "
                    f"steps), got {delay_rows.tolist()[:8]}"
                )
            delay_rows = delay_rows.long()
        self.delay_rows = delay_rows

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
        per_row = [1] * (flat.ndim - 1)
        slot = head.view(n, 1, *per_row).expand(n, 1, *flat.shape[1:])
        if self.delay_rows is None:
            applied = ring.gather(1, slot).squeeze(1)  # the oldest: chosen `steps` steps ago
            kept = applied
        else:
            delay = self.delay_rows.to(flat.device)
            if delay.shape[0] != n:
                raise TransformConfigError(
                    f"ActionDelay holds {delay.shape[0]} per-sub-env delays for a batch of {n}; "
                    "set_sub_env_delay again after resizing the env"
                )
            # The action chosen d steps ago sits d slots behind the write head (d = steps: the head).
            read = ((head - delay) % self.steps).view(n, 1, *per_row).expand(n, 1, *flat.shape[1:])
            kept = ring.gather(1, slot).squeeze(1)
            applied = torch.where((delay == 0).view(n, *per_row), flat, ring.gather(1, read).squeeze(1))
        # A sub-env that does not step keeps its ring (writes back what the head held).
        written = torch.where(stepping.view(n, *per_row), flat, kept)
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
