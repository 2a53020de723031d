"""Assembly of the 83-D actor observation (SPEC §4) and the 338-D critic state, from the layout table.

Each block is computed by its own function and written into the slice that `layout.BLOCKS`
names, so the assembly order can never drift from the table. Zero communication (SPEC §3): the
target, mode and delay blocks read only the pursuer's own memory; only the teammate, slot and
encirclement blocks read teammates' states (they are the team-coupled channels the 50-D profile
removes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from pursuit.env.dynamics import world_to_body
from pursuit.env.layout import OBS_LAYOUT, STATE_DIM
from pursuit.env.reward import largest_angular_gap
from pursuit.env.state import GameState

POS_SCALE = 60.0  # m: the visibility range; relative positions are divided by it
VEL_SCALE = 10.0  # m/s: about the fastest evader
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ObsScales:
    max_speed: torch.Tensor  # [3] body-frame speed bounds
    yaw_rate_max: float | torch.Tensor  # a float, or [E, 1] per sub-env
    dt: float
    memory_horizon: int
    slot_radius: float  # m: encirclement slot points lie this far from the evader estimate
    extent: torch.Tensor  # [3] world size in metres


def tracking_mode(state: GameState, memory_horizon: int) -> torch.Tensor:
    """bool [E, N]: the pursuer saw the evader within the memory horizon."""
    return state.ever_seen & (state.since_seen < memory_horizon)


def _teammates(state: GameState) -> torch.Tensor:
    """[E, N, 24]: the 3 nearest teammates (alive first) x [dp(3), dv(3), distance, alive], body frame."""
    pos, vel, alive, yaw = state.pos, state.vel, state.alive, state.yaw
    n = pos.shape[-2]
    k = torch.arange(n - 1, device=pos.device)
    others = k + (k >= torch.arange(n, device=pos.device).unsqueeze(-1))  # [N, N-1]: every j != i
    e = pos.shape[0]

    def mates(x):  # x[:, others], by index_select (the same values, faster on the CPU)
        return x.index_select(1, others.reshape(-1)).view(e, n, n - 1, *x.shape[2:])

    dp = mates(pos) - pos.unsqueeze(-2)  # [E, N, N-1, 3]
    dv = mates(vel) - vel.unsqueeze(-2)
    dist = dp.norm(dim=-1, keepdim=True)
    mate_alive = mates(alive).unsqueeze(-1)
    c, s = torch.cos(yaw)[..., None, None], torch.sin(yaw)[..., None, None]
    body = _to_body(torch.stack((dp / POS_SCALE, dv / VEL_SCALE), -2), c, s).flatten(-2)  # [E, N, N-1, 6]
    feats = torch.cat((body, dist / POS_SCALE, mate_alive.to(dist.dtype)), -1)
    order = torch.argsort((dist + (~mate_alive).to(dist.dtype) * 1e6).squeeze(-1), dim=-1, stable=True)
    # Rows of 8 picked by flat index: index_select of contiguous rows beats a gather on the CPU.
    rows = (torch.arange(e * n, device=pos.device) * (n - 1)).view(e, n, 1) + order
    return feats.reshape(-1, feats.shape[-1]).index_select(0, rows.reshape(-1)).view(e, n, -1)


def _slot_and_encirclement(state: GameState, slot_radius: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Slot block [E, N, 7] and encirclement block [E, N, 2], around each pursuer's own estimate.

    Project choice: pursuer i places the team on the circle around its own last sighting; the
    alive pursuers, ordered by bearing, take slots 0..n-1 spaced 2pi/n apart, rotated to best fit
    their bearings (circular mean). Both blocks are zero while i has no estimate or is not alive."""
    pos, alive = state.pos, state.alive
    n = pos.shape[-2]
    ref = state.seen_pos  # [E, N(i), 3]
    rel = pos.unsqueeze(-3) - ref.unsqueeze(-2)  # [E, N(i), N(j), 3]
    theta = torch.remainder(torch.atan2(rel[..., 1], rel[..., 0]), TWO_PI)
    valid = state.ever_seen.unsqueeze(-1) & alive.unsqueeze(-2)  # [E, i, j]
    me = (state.ever_seen & alive).unsqueeze(-1)

    gap = largest_angular_gap(theta, valid) / TWO_PI
    own_theta = torch.diagonal(theta, dim1=-2, dim2=-1).unsqueeze(-1)  # [E, i, 1]
    ahead = torch.remainder(theta - own_theta, TWO_PI)
    eye = torch.eye(n, dtype=torch.bool, device=pos.device)
    ahead = torch.where(valid & ~eye, ahead, torch.full_like(ahead, TWO_PI))
    own_gap = ahead.amin(-1) / TWO_PI
    encircle = torch.stack((gap, own_gap), -1) * me.to(gap.dtype)

    # rank[i, j] = position of j among the valid bearings around i's estimate (ties by index).
    masked = torch.where(valid, theta, torch.full_like(theta, TWO_PI + 1.0))
    rank = torch.argsort(torch.argsort(masked, dim=-1, stable=True), dim=-1)  # [E, i, j]
    count = valid.sum(-1, keepdim=True).clamp(min=1)
    spacing = TWO_PI / count.to(theta.dtype)
    offset = theta - rank.to(theta.dtype) * spacing
    vf = valid.to(theta.dtype)
    phase = torch.atan2((torch.sin(offset) * vf).sum(-1), (torch.cos(offset) * vf).sum(-1))
    own_rank = torch.diagonal(rank, dim1=-2, dim2=-1)
    angle = phase + own_rank.to(theta.dtype) * spacing.squeeze(-1)
    slot_point = ref + slot_radius * torch.stack(
        (torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)), -1
    )
    to_slot = world_to_body(slot_point - pos, state.yaw) / POS_SCALE
    one_hot = torch.nn.functional.one_hot(own_rank.clamp(max=3), 4).to(theta.dtype)
    slot = torch.cat((one_hot, to_slot), -1) * me.to(theta.dtype)
    return slot, encircle


def _to_body(v: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """R_z(-yaw) v for vectors [..., K, 3] with cos / sin of the yaw [..., 1] (computed once)."""
    x, y = v[..., 0], v[..., 1]
    return torch.stack((cos * x + sin * y, cos * y - sin * x, v[..., 2]), -1)


# The team-coupled blocks: a third of the observation's cost at 4,096 sub-envs (their sorts and
# pairwise geometry), and read by no 50-D policy.
SKIPPABLE = ("teammates", "slot", "encirclement")


def build_observation(
    state: GameState, lidar: torch.Tensor, guidance_world: torch.Tensor, scales: ObsScales,
    skip: frozenset = frozenset(),
) -> torch.Tensor:
    """[E, N, 83] actor observations, block by block per `layout.OBS_LAYOUT`. The blocks of
    ``skip`` (some of ``SKIPPABLE``: ones no reader of this env's observation reads) are zeros."""
    e, n = state.pos.shape[:2]
    yaw = state.yaw
    cos, sin = torch.cos(yaw), torch.sin(yaw)
    seen = state.ever_seen.unsqueeze(-1).to(lidar.dtype)
    # The world vectors that share the current body frame, rotated in one go: target dp, target dv,
    # acceleration, guidance.
    world = torch.stack(
        (state.seen_pos - state.pos, state.seen_vel - state.vel, state.acc, guidance_world), -2
    )
    body = _to_body(world, cos.unsqueeze(-1), sin.unsqueeze(-1))
    blocks = {
        "lidar": lidar,
        "target_dp": body[..., 0, :] * (seen / POS_SCALE),
        "target_dv": body[..., 1, :] * (seen / VEL_SCALE),
        # In the body frame the velocity was commanded in (yaw before the last turn), so the block
        # is exactly the executed command / bounds, within [-1, 1].
        "self_v": world_to_body(state.vel, yaw - scales.dt * state.yaw_rate) / scales.max_speed,
        "self_a": (body[..., 2, :] * (scales.dt / 2.0) / scales.max_speed).clamp(-1.0, 1.0),
        "imu": torch.stack((sin, cos, state.yaw_rate / scales.yaw_rate_max), -1),
        "teammates": lidar.new_zeros(e, n, 24) if "teammates" in skip else _teammates(state),
        "guidance": body[..., 3, :],
        "agent_id": torch.eye(n, device=lidar.device, dtype=lidar.dtype).expand(e, n, n),
        "mode": tracking_mode(state, scales.memory_horizon).unsqueeze(-1).to(lidar.dtype),
        "delay": (state.since_seen.to(lidar.dtype) / scales.memory_horizon).clamp(max=1.0).unsqueeze(-1),
    }
    if {"slot", "encirclement"} <= skip:
        blocks["slot"], blocks["encirclement"] = lidar.new_zeros(e, n, 7), lidar.new_zeros(e, n, 2)
    else:
        blocks["slot"], blocks["encirclement"] = _slot_and_encirclement(state, scales.slot_radius)
    # Concatenated in the table's order; the check ties each block's width to its slice.
    assert all(blocks[b.name].shape[-1] == b.size for b in OBS_LAYOUT)
    return torch.cat([blocks[b.name] for b in OBS_LAYOUT], -1)


def build_state(obs: torch.Tensor, state: GameState, scales: ObsScales) -> torch.Tensor:
    """[E, 338] critic state: the pursuers' observations, evader position (to [-1, 1]) and velocity."""
    evader = torch.cat((state.evader_pos / scales.extent * 2.0 - 1.0, state.evader_vel / VEL_SCALE), -1)
    out = torch.cat((obs.flatten(-2), evader), -1)
    assert out.shape[-1] == STATE_DIM
    return out
