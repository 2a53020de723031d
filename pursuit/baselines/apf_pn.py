"""APF+PN, the scripted baseline of SPEC §8: potential fields plus proportional navigation.

Each pursuer reads only its own 83-D actor observation (the "full" profile; body-frame blocks of
`pursuit.env.layout`) and commands, in body frame:

    v = v_attract + F_obstacles + F_teammates,     yaw rate ∝ azimuth of v_attract

- attraction: when the evader is freshly seen (mode = 1 and few steps since the sighting), velocity-form
  proportional navigation: full speed along the line of sight r̂ plus a lateral term that cancels the
  line-of-sight rotation, v⊥ = v_own⊥ + N·v_rel⊥. Otherwise the guidance direction g at full
  speed (in tracking mode g leads to the last-known evader position, in search mode to the frontier):
  the straight line to that goal for APF+PN (`env.guidance=euclidean`, the paper's "fundamentally
  local" controller, the row of record since 2026-12-21), the geodesic first leg for APF+PN+G
  (`baseline=apf_pn_g`, a project addition). The controller is the same; only the env's guidance differs;
- obstacle repulsion (Khatib's potential) from every LiDAR ray shorter than an influence distance;
- teammate repulsion, the same potential on the teammate block's relative positions.

The command is scaled down along its own direction to fit the body-frame bounds, then expressed in
action units, so bounds hold by construction; the yaw command is a saturated proportional turn.
Gains are project choices, documented in docs/evaluation.md.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from pursuit.env.keys import ACTION, OBS
from pursuit.env.layout import BLOCKS, OBS_DIM, PROFILES, masked_slice
from pursuit.env.observation import POS_SCALE, VEL_SCALE
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS

_TEAMMATE_FIELDS = 8  # per teammate: dp (3), dv (3), distance (1), alive (1)


_READS = ("lidar", "target_dp", "target_dv", "self_v", "guidance", "mode", "delay")


class ApfPnController(nn.Module):
    """Batched APF+PN on observations [..., 83] -> actions [..., 4] in [-1, 1].

    ``blocks`` (default: the full profile) names the observation's blocks, so that the same
    controller reads a masked observation (the APF+PN+G prior of a residual actor, baselines.priors):
    without the teammates block (the 50-D lite profile) there is no teammate repulsion."""

    def __init__(
        self,
        max_speed: tuple[float, float, float] = (8.0, 4.0, 3.0),
        *,
        blocks: tuple[str, ...] = PROFILES["full"],
        lidar_range: float = 30.0,
        target_scale: float = POS_SCALE,  # metres per unit of the target Δp block
        velocity_scale: float = VEL_SCALE,  # m/s per unit of the target Δv block
        teammate_scale: float = POS_SCALE,  # metres per unit of a teammate Δp
        pn_gain: float = 1.0,  # N; a velocity command with an immediate response is stable for 0 < N < 2
        obstacle_influence: float = 10.0,  # m
        obstacle_gain: float = 300.0,  # m^3/s: a wall at 3 m pushes back at ~7 m/s
        teammate_influence: float = 8.0,  # m
        teammate_gain: float = 200.0,  # m^3/s
        yaw_gain: float = 2.0,  # action units per radian of heading error (saturates at ±1)
        fresh_sighting: float = 0.05,  # delay channel below this counts as "seen now"
    ):
        super().__init__()
        self.obs_dim = sum(BLOCKS[b].size for b in blocks)
        self.slices = {name: masked_slice(blocks, name) for name in (*_READS, "teammates")}
        missing = [name for name in _READS if self.slices[name] is None]
        if missing:
            raise ValueError(f"APF+PN reads the {', '.join(_READS)} blocks; the observation {list(blocks)} "
                             f"lacks {missing}")
        self.register_buffer("max_speed", torch.tensor(max_speed, dtype=torch.float32))
        rays = NEIGHBOUR_OFFSETS.to(torch.float32)
        self.register_buffer("ray_directions", rays / rays.norm(dim=-1, keepdim=True))
        self.lidar_range = lidar_range
        self.target_scale = target_scale
        self.velocity_scale = velocity_scale
        self.teammate_scale = teammate_scale
        self.pn_gain = pn_gain
        self.obstacle_influence = obstacle_influence
        self.obstacle_gain = obstacle_gain
        self.teammate_influence = teammate_influence
        self.teammate_gain = teammate_gain
        self.yaw_gain = yaw_gain
        self.fresh_sighting = fresh_sighting

    @staticmethod
    def _khatib(distance: torch.Tensor, influence: float, gain: float) -> torch.Tensor:
        """Magnitude of the repulsive potential's gradient, zero beyond the influence distance."""
        d = distance.clamp_min(0.5)
        return gain * (1.0 / d - 1.0 / influence).clamp_min(0.0) / d.square()

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        if observation.shape[-1] != self.obs_dim:
            full = self.obs_dim == OBS_DIM
            fix = "; evaluate it without an observation mask (profile full)" if full else ""
            raise ValueError(f"APF+PN reads {'the full' if full else 'a'} {self.obs_dim}-D observation, "
                             f"got {observation.shape[-1]}-D{fix}")
        obs = observation.to(self.max_speed.dtype)
        at = self.slices
        lidar = obs[..., at["lidar"]] * self.lidar_range
        push = self._khatib(lidar, self.obstacle_influence, self.obstacle_gain)
        f_obstacle = -(push @ self.ray_directions)  # [..., 26] @ [26, 3]

        f_team = 0.0
        if at["teammates"] is not None:
            mates = obs[..., at["teammates"]].unflatten(-1, (-1, _TEAMMATE_FIELDS))
            mate_dp = mates[..., 0:3] * self.teammate_scale
            mate_dist = mate_dp.norm(dim=-1)
            alive = mates[..., 7] > 0.5
            mate_push = self._khatib(mate_dist, self.teammate_influence, self.teammate_gain) * alive
            mate_dir = mate_dp / mate_dist.clamp_min(1e-6).unsqueeze(-1)
            f_team = -(mate_push.unsqueeze(-2) @ mate_dir).squeeze(-2)

        speed = self.max_speed[0]
        r = obs[..., at["target_dp"]] * self.target_scale
        r_hat = r / r.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        v_rel = obs[..., at["target_dv"]] * self.velocity_scale
        v_own = obs[..., at["self_v"]] * self.max_speed

        def lateral(v: torch.Tensor) -> torch.Tensor:
            return v - (v * r_hat).sum(-1, keepdim=True) * r_hat

        v_pn = speed * r_hat + lateral(v_own) + self.pn_gain * lateral(v_rel)
        guidance = obs[..., at["guidance"]]
        v_guide = speed * guidance / guidance.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        seen = (obs[..., at["mode"]] > 0.5) & (
            obs[..., at["delay"]] < self.fresh_sighting
        )
        v_attract = torch.where(seen, v_pn, v_guide)

        velocity = v_attract + f_obstacle + f_team
        # Shrink along the command's own direction until every component fits its bound.
        over = (velocity.abs() / self.max_speed).amax(-1, keepdim=True).clamp_min(1.0)
        v_action = velocity / over / self.max_speed
        heading_error = torch.atan2(v_attract[..., 1], v_attract[..., 0])
        yaw_action = (self.yaw_gain * heading_error).unsqueeze(-1)
        return torch.cat([v_action, yaw_action], -1).clamp(-1.0, 1.0)


def make_apf_pn_policy(env_config=None, **gains) -> TensorDictModule:
    """APF+PN as a policy module: reads ("agents", "observation"), writes ("agents", "action")."""
    kwargs = dict(gains)
    if env_config is not None:
        kwargs.setdefault("max_speed", tuple(float(x) for x in env_config.max_speed))
        kwargs.setdefault("lidar_range", float(env_config.lidar_range))
    return TensorDictModule(
        ApfPnController(**kwargs), in_keys=[OBS], out_keys=[ACTION]
    )
