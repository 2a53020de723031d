"""The training visibility gate's rule (SPEC §7), written once: the env applies it to the guidance
(`pursuit.env.game.Game.gate_closed`) and the `VisibilityGate` transform to the observation."""

from __future__ import annotations

import torch


def gate_open(explored_ratio: torch.Tensor, steps: torch.Tensor, tau: float, timeout_steps: int | None,
              chase: torch.Tensor | None = None) -> torch.Tensor:
    """bool, per sub-env: its gate is open once its team's explored ratio exceeds ``tau`` or the
    episode has taken ``timeout_steps`` steps (None: no timeout), and from the start in a chase
    start (``chase``: its pursuers saw the evader in the rollout the snapshot was taken from)."""
    opened = explored_ratio > tau
    if timeout_steps is not None:
        opened = opened | (steps >= timeout_steps)
    if chase is not None:
        opened = opened | chase
    return opened
