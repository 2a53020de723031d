"""The batched game state: one tensorclass with leading dimension E (sub-environments).

Only data lives here. Positions are world metres, velocities world-frame m/s; N = 4 pursuers.
A partial reset is ``state[mask] = spawned`` and a step maps a state and an action to a new
state plus events (`pursuit.env.dynamics`). Per sub-environment this is about 1.2 KiB on the
Stage-5 map (the explored mask is 31 int64 words), far inside SPEC §10's 16 KiB.
"""

from __future__ import annotations

import torch
from tensordict import tensorclass


@tensorclass
class GameState:
    pos: torch.Tensor  # [E, N, 3] pursuer positions
    yaw: torch.Tensor  # [E, N] pursuer yaw, wrapped to [-pi, pi)
    vel: torch.Tensor  # [E, N, 3] world-frame velocity over the last step
    acc: torch.Tensor  # [E, N, 3] world-frame finite-difference acceleration
    yaw_rate: torch.Tensor  # [E, N] commanded yaw rate of the last step
    alive: torch.Tensor  # bool [E, N]; False after a crash when crashes do not terminate
    evader_pos: torch.Tensor  # [E, 3]
    evader_vel: torch.Tensor  # [E, 3]
    evader_heading: torch.Tensor  # [E, 3] unit wander heading (repulsive / random behaviours)
    visible: torch.Tensor  # bool [E, N] pursuer i saw the evader this step (the evader sees it too)
    seen_pos: torch.Tensor  # [E, N, 3] each pursuer's own last sighting (zero communication)
    seen_vel: torch.Tensor  # [E, N, 3]
    since_seen: torch.Tensor  # int32 [E, N] steps since that sighting (large when never seen)
    ever_seen: torch.Tensor  # bool [E, N]
    goal_cell: torch.Tensor  # long [E, N] frontier goal cell
    dist: torch.Tensor  # [E, N] true pursuer-evader distance at the last step (for delta d)
    explored: torch.Tensor  # int64 [E, W] bit-packed explored cells (see tables.py)
    explored_ratio: torch.Tensor  # [E] explored share of the free voxels (updated when `explored` changes)
    step: torch.Tensor  # int32 [E] steps taken in this episode
    in_shield: torch.Tensor  # bool [E, N] within the shield distance of an obstacle at the last step
    crashed_ever: torch.Tensor  # bool [E] a crash happened this episode (clean success needs none)
    episode_return: torch.Tensor  # [E] sum of the team reward (mean over alive pursuers)
    # bool [E]: the episode began mid-chase, from a snapshot of the prior's own rollout (training
    # only: PursuitEnv.set_chase_starts); its training gate stays open.
    chase: torch.Tensor
    # int32 [E]: the step count at which the episode is cut (truncated): env.max_steps, or less
    # for a chase start with a chase limit (train.chase_starts.max_steps).
    step_limit: torch.Tensor


def state_bytes_per_env(state: GameState) -> int:
    """Bytes one sub-environment's state occupies (for the SPEC §10 budget check)."""
    total = 0
    for value in state.to_dict().values():
        total += value[0].numel() * value.element_size()
    return total
