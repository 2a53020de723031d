"""Motion and events of SPEC §2: pursuer kinematics, the evader behaviours, crash / shield / capture.

Pure batched functions of tensors (plus the per-map tables they look up). Shapes: E sub-envs,
N pursuers; positions [E, N, 3] / [E, 3] in world metres.
"""

from __future__ import annotations

import functools
import math

import torch

from pursuit.env.tables import MapTables
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS

# Fallback order for an evader move that would enter an occupied voxel: keep as many axes of the
# move as possible (slide along walls), ending with standing still, which is always free.
_SLIDE_MASKS = torch.tensor(
    [[1, 1, 1], [1, 1, 0], [1, 0, 1], [0, 1, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]],
    dtype=torch.float32,
)


@functools.lru_cache(maxsize=8)
def _slide_masks(device: torch.device) -> torch.Tensor:
    return _SLIDE_MASKS.to(device)  # one copy per device, not one host-to-device copy per step


@functools.lru_cache(maxsize=8)
def _stay_or_step(device: torch.device) -> torch.Tensor:
    """[27, 3]: no move, then the 26 neighbour offsets."""
    return torch.cat((torch.zeros(1, 3, dtype=torch.long), NEIGHBOUR_OFFSETS)).to(device)


def wrap_angle(angle: torch.Tensor) -> torch.Tensor:
    """Angles wrapped to [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2.0 * math.pi) - math.pi


def body_to_world(v: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotate body-frame vectors [..., 3] by R_z(yaw) into the world frame."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = v[..., 0], v[..., 1]
    return torch.stack((c * x - s * y, s * x + c * y, v[..., 2]), -1)


def world_to_body(v: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotate world-frame vectors [..., 3] by R_z(-yaw) into the body frame."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    x, y = v[..., 0], v[..., 1]
    return torch.stack((c * x + s * y, -s * x + c * y, v[..., 2]), -1)


def unit(v: torch.Tensor, eps: float = 1e-9) -> torch.Tensor:
    """Unit vectors along v [..., 3]; zero where v is zero."""
    n = v.norm(dim=-1, keepdim=True)
    return torch.where(n > eps, v / n.clamp(min=eps), torch.zeros_like(v))


def commanded_velocity(action: torch.Tensor, max_speed: torch.Tensor, yaw_rate_max):
    """Scale a policy action in [-1, 1]^4 to the body-frame command (v [..., 3], yaw rate [...])."""
    a = action.clamp(-1.0, 1.0)
    return a[..., :3] * max_speed, a[..., 3] * yaw_rate_max


def pursuer_kinematics(pos, yaw, action, alive, max_speed, yaw_rate_max, dt: float):
    """One step of p' = p + dt R_z(yaw) v, yaw' = yaw + dt yaw_rate. Pursuers not alive stay frozen.

    Returns (new_pos, new_yaw, world velocity, yaw rate)."""
    v_body, yaw_rate = commanded_velocity(action, max_speed, yaw_rate_max)
    live = alive.to(pos.dtype)
    vel = body_to_world(v_body, yaw) * live.unsqueeze(-1)
    yaw_rate = yaw_rate * live
    return pos + dt * vel, wrap_angle(yaw + dt * yaw_rate), vel, yaw_rate


def pursuer_events(
    tables: MapTables,
    pos,
    vel,
    alive,
    lidar_min_m,
    *,
    team_crash_distance: float,
    shield_distance: float,
    collision: str = "shield",
    was_in_shield: torch.Tensor | None = None,
    impact_speed_scale: float = 8.0,
) -> dict[str, torch.Tensor]:
    """Collision and shield flags [E, N] of the alive pursuers at their new positions.

    obstacle_hit: inside an occupied voxel or outside the world. team_hit: closer than
    ``team_crash_distance`` to another alive pursuer. The shield depends on ``collision``:

    * ``"shield"`` (the paper's unified 1_col, the default): the pursuer's exact clearance
      (`MapTables.clearance`) under ``shield_distance`` without an obstacle hit is a shield
      trigger, and a trigger is a collision like the other two (``crash``).
    * ``"voxel"`` (the earlier reading): only obstacle and team hits are collisions; the shield is a
      penalty while the LiDAR minimum ``lidar_min_m`` is under ``shield_distance``, and with
      ``was_in_shield`` (the last step's in_shield) only its onset counts (``shield_event: entry``).

    A hit is never also a shield event (project choice). in_shield: the proximity, whatever the last
    step was. impact: kappa = speed / 8 m/s at a collision."""
    obstacle_hit = alive & tables.blocked(pos)
    gap = torch.cdist(pos, pos)
    n = pos.shape[-2]
    others = ~torch.eye(n, dtype=torch.bool, device=pos.device)
    close = (gap < team_crash_distance) & others & alive.unsqueeze(-1) & alive.unsqueeze(-2)
    team_hit = close.any(-1)
    if collision == "shield":
        in_shield = alive & ~obstacle_hit & (tables.clearance(pos) < shield_distance)
        shield = in_shield
        crash = obstacle_hit | team_hit | shield
    else:
        in_shield = alive & ~obstacle_hit & (lidar_min_m < shield_distance)
        shield = in_shield if was_in_shield is None else in_shield & ~was_in_shield
        crash = obstacle_hit | team_hit
    impact = crash.to(pos.dtype) * vel.norm(dim=-1) / impact_speed_scale
    return {
        "obstacle_hit": obstacle_hit,
        "team_hit": team_hit,
        "shield": shield,
        "in_shield": in_shield,
        "crash": crash,
        "impact": impact,
    }


def capture_flags(pos, evader_pos, alive, capture_radius: float):
    """Distances [E, N] and team capture [E]: some alive pursuer within the capture radius."""
    dist = (pos - evader_pos.unsqueeze(-2)).norm(dim=-1)
    return dist, ((dist <= capture_radius) & alive).any(-1)


# ----- evader ---------------------------------------------------------------------------------
# ``speed`` (and the pursuers' ``yaw_rate_max``) is a float, or a tensor [E, 1] when each sub-env has
# its own (`Game.set_sub_env_params`); the arithmetic broadcasts either way.
def evader_repulsive(
    evader_pos, pursuer_pos, sensed, heading, push, noise, *, speed, wander_noise: float = 0.2
):
    """SPEC §2 `repulsive`: flee the sensed pursuers (each weighted by 1 / distance), add the
    obstacle repulsion ``push`` [E, 3] (see `MapTables.push_at`), wander when nothing is sensed.

    Returns (velocity [E, 3] of magnitude ``speed``, new wander heading [E, 3])."""
    away = evader_pos.unsqueeze(-2) - pursuer_pos
    d = away.norm(dim=-1, keepdim=True).clamp(min=1.0)
    flee = (away / d.square() * sensed.unsqueeze(-1).to(away.dtype)).sum(-2)
    threat = sensed.any(-1, keepdim=True)
    heading = unit(heading + wander_noise * noise)
    desired = torch.where(threat, unit(flee), heading) + push
    return speed * unit(desired), heading


def evader_random(heading, noise, *, speed, turn_noise: float = 0.6):
    """SPEC §2 `random`: a random walk of the heading at constant speed."""
    heading = unit(heading + turn_noise * noise)
    return speed * heading, heading


def evader_geodesic(tables: MapTables, planner, evader_pos, pursuer_pos, alive, *, speed, dt: float):
    """SPEC §2 `geodesic`: head for the neighbouring free cell (or stay in the current one) that
    maximises the smallest geodesic distance to the alive pursuers."""
    offsets = _stay_or_step(evader_pos.device)
    here = tables.voxel_of(evader_pos)
    cand = tables.voxel_centre(here.unsqueeze(-2) + offsets)  # [E, 27, 3]
    free = ~tables.blocked(cand)
    e, k, n = cand.shape[0], cand.shape[1], pursuer_pos.shape[-2]
    geo = planner.distance(
        cand.unsqueeze(-2).expand(e, k, n, 3), pursuer_pos.unsqueeze(-3).expand(e, k, n, 3)
    )
    geo = torch.where(alive.unsqueeze(-2), geo, torch.full_like(geo, float("inf")))
    score = torch.where(free, geo.amin(-1), torch.full_like(geo[..., 0], -1.0))
    target = cand.gather(-2, score.argmax(-1).view(e, 1, 1).expand(e, 1, 3)).squeeze(-2)
    delta = target - evader_pos
    step = delta.norm(dim=-1, keepdim=True)
    reach = speed * dt
    return torch.where(step > reach, speed * unit(delta), delta / dt)


def move_evader(tables: MapTables, pos, velocity, dt: float):
    """Move by velocity * dt, sliding along walls: the first of the masked moves (all axes, two
    axes, one axis, none) that stays in a free voxel. Returns (new_pos, actual velocity)."""
    masks = _slide_masks(pos.device).to(pos.dtype)
    cand = pos.unsqueeze(-2) + dt * velocity.unsqueeze(-2) * masks  # [E, 8, 3]
    ok = ~tables.blocked(cand)
    ok[..., -1] = True  # standing still in a free voxel is always possible
    first = ok.to(torch.int8).argmax(-1)
    new = cand.gather(-2, first.view(-1, 1, 1).expand(-1, 1, 3)).squeeze(-2)
    return new, (new - pos) / dt
