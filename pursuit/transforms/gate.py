"""``VisibilityGate``: the training-time withholding of the target channels (SPEC §7)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from pursuit.env.config import GATE_TIMEOUT_STEPS
from pursuit.env.gate_rule import gate_open
from pursuit.env.layout import GATED_BLOCKS, indices
from pursuit.transforms._channels import (
    CHASE_KEY,
    EXPLORED_KEY,
    MAX_SLICE_RUNS,
    OBS_KEY,
    PARTIAL_STEP_KEY,
    RESET_KEY,
    ChannelTransform,
    TransformConfigError,
    per_env,
    rows_mask,
    runs,
)


def _check_tau(tau: float | None) -> float | None:
    if tau is None:
        return None
    tau = float(tau)
    if not (math.isfinite(tau) and 0.0 <= tau <= 1.0):
        raise TransformConfigError(f"gate tau must be null or a ratio in [0, 1], got {tau}")
    return tau


class VisibilityGate(ChannelTransform):
    """Zero the sighting-derived channels of each sub-env until it has explored enough: the target
    channels (Δp, Δv, mode, δ) and the 83-D profile's slot and encirclement blocks
    (`pursuit.env.layout.GATED_BLOCKS`); the env withholds the guidance's share.

    TRAINING ONLY: the evaluation builder never adds this transform, so evaluation never gates.

    A sub-env's gate is closed while ``explored_ratio <= tau`` and ``episode steps < timeout_steps``;
    it opens on the first observation where the explored ratio (root ``("info", "explored_ratio")``,
    a ratio that only grows within an episode) exceeds ``tau`` or the episode has taken
    ``timeout_steps`` steps. The step count is the transform's own per-env counter: 0 on the reset
    observation, n on the observation returned by the n-th step; a (partial) reset zeroes the rows
    it resets.

    Args:
        tau: explored-ratio threshold in [0, 1], or None for no gating (the counter still runs, so
            a curriculum may set ``gate.tau`` mid-episode).
        timeout_steps: steps after which the gate opens regardless; None disables the timeout.

    ``"state"`` (the centralised critic's input) is not gated: the critic is privileged anyway.
    """

    # Buffers with one row per sub-env (dim 0): what evaluation's compaction slices.
    per_env_buffers = ("steps", "closed")

    def __init__(
        self,
        tau: float | None,
        timeout_steps: int | None = GATE_TIMEOUT_STEPS,
        observation_key=OBS_KEY,
        explored_key=EXPLORED_KEY,
    ):
        super().__init__(observation_key)
        self.tau = tau
        if timeout_steps is not None and (isinstance(timeout_steps, bool) or int(timeout_steps) < 0):
            raise TransformConfigError(
                f"gate timeout_steps must be null or an integer >= 0, got {timeout_steps}"
            )
        self.timeout_steps = None if timeout_steps is None else int(timeout_steps)
        self.explored_key = explored_key
        self.__dict__["_targets"] = frozenset(indices(GATED_BLOCKS))
        self.register_buffer("steps", None, persistent=False)  # long [*B], episode steps per sub-env
        self.register_buffer("closed", None, persistent=False)  # bool [*B], as of the last output
        self.__dict__["_target_masks"] = {}
        self.__dict__["_target_run_cache"] = {}

    @property
    def tau(self) -> float | None:
        return self.__dict__["_tau"]

    @tau.setter
    def tau(self, value: float | None) -> None:
        self.__dict__["_tau"] = _check_tau(value)

    def _target_mask(self, channels: tuple[int, ...], device) -> torch.Tensor:
        """Bool [C]: which of ``channels`` are target channels. Cached per layout: the gate's own
        input and a later noise transform's input may differ."""
        cached = self._target_masks.get(channels)
        if cached is None or cached.device != torch.device(device):
            cached = torch.tensor([c in self._targets for c in channels], device=device)
            self._target_masks[channels] = cached
        return cached

    def _target_runs(self, channels: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
        """The target channels' positions in ``channels`` as ranges (``_channels.runs``), cached."""
        cached = self._target_run_cache.get(channels)
        if cached is None:
            cached = runs(j for j, c in enumerate(channels) if c in self._targets)
            self._target_run_cache[channels] = cached
        return cached

    def withheld(self, channels: tuple[int, ...], observation: torch.Tensor) -> torch.Tensor | None:
        """Entries of ``observation`` (laid out as ``channels``) this gate zeroed on its last output."""
        if (
            self.tau is None
            or self.closed is None
            or self.closed.shape != observation.shape[: self.closed.ndim]
        ):
            return None
        return per_env(self.closed, observation) & self._target_mask(channels, observation.device)

    def _counter(self, batch_shape: torch.Size, device) -> torch.Tensor:
        if self.steps is None or self.steps.shape != batch_shape:
            self.steps = torch.zeros(batch_shape, dtype=torch.long, device=device)
        elif self.steps.device != torch.device(device):
            self.steps = self.steps.to(device)
        return self.steps

    def _gate(self, tensordict: TensorDictBase, explored_required: bool) -> TensorDictBase:
        observation = tensordict.get(self.observation_key, None)
        if observation is None:
            if self.missing_tolerance:
                return tensordict
            raise KeyError(f"VisibilityGate: no {self.observation_key} in the env output")
        steps = self._counter(tensordict.batch_size, observation.device)
        if self.tau is None:
            self.closed = torch.zeros_like(steps, dtype=torch.bool)
            return tensordict
        explored = tensordict.get(self.explored_key, None)
        if explored is None:
            if explored_required:
                raise TransformConfigError(
                    f"VisibilityGate needs the env to report {self.explored_key} on every step"
                )
            explored = torch.zeros(steps.shape, device=observation.device)
        explored = explored.reshape(*steps.shape, -1)[..., 0]
        chase = tensordict.get(CHASE_KEY, None)  # a chase start (PursuitEnv.set_chase_starts)
        chase = None if chase is None else chase.reshape(*steps.shape, -1)[..., 0]
        self.closed = ~gate_open(explored, steps, self.tau, self.timeout_steps, chase)
        channels = self.input_channels(observation.shape[-1])
        target_runs = self._target_runs(channels)
        closed = per_env(self.closed, observation)
        if 0 < len(target_runs) <= MAX_SLICE_RUNS:
            # The same values as masked_fill(closed & target mask, 0), 5x faster at 4,096
            # sub-envs (2026-12-24): a copy, then the closed sub-envs' target slices zeroed.
            gated = observation.clone()
            for a, b in target_runs:
                gated[..., a:b].masked_fill_(closed, 0)
        else:
            gated = observation.masked_fill(closed & self._target_mask(channels, observation.device), 0)
        tensordict.set(self.observation_key, gated)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        observation = next_tensordict.get(self.observation_key, None)
        device = observation.device if observation is not None else next_tensordict.device
        steps = self._counter(next_tensordict.batch_size, device)
        stepping = rows_mask(tensordict.get(PARTIAL_STEP_KEY, None), steps.shape, steps.device)
        self.steps = steps + stepping.long()
        return self._gate(next_tensordict, explored_required=True)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        observation = tensordict_reset.get(self.observation_key, None)
        device = observation.device if observation is not None else tensordict_reset.device
        steps = self._counter(tensordict_reset.batch_size, device)
        flags = tensordict.get(RESET_KEY, None) if tensordict is not None else None
        reset = rows_mask(flags, steps.shape, steps.device)
        self.steps = steps.masked_fill(reset, 0)
        return self._gate(tensordict_reset, explored_required=False)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._gate(next_tensordict, explored_required=True)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise TransformConfigError(
            "VisibilityGate counts episode steps, so it only works inside a TransformedEnv"
        )

    def __repr__(self) -> str:
        return f"VisibilityGate(tau={self.tau}, timeout_steps={self.timeout_steps})"
