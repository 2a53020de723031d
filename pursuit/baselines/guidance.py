"""GUIDANCE: the residual actor's prior flown alone, a scripted reference (no training).

The learned baselines of ``+experiment=paper_cpu`` are residual actors (``model.guidance_prior``):
their loc is the guidance-following command of ``GuidancePrior`` (below) plus the network's
output. This policy is that command with the network's output at zero, i.e. what an untrained
residual actor does greedily: fly along the pursuer's own body-frame guidance direction at the
highest speed the bounds allow, holding its heading (``model.prior_yaw_gain`` 0, since 2026-12-22;
earlier runs turned toward it at 2 action units per radian), and braking on its own LiDAR so that
it closes on no return faster than a delayed command can stop (``model.prior_brake``, since
2026-12-22, later). It reads only the OURS-LITE observation's guidance and LiDAR channels.
Scoring it beside a learned run says how much learning added to the planner, and, under a stress
suite, whether a failure belongs to the planner's feedback or to the learned
residual (docs/evaluation.md). A project addition: the paper has no such row.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from pursuit.env.keys import ACTION, OBS
from pursuit.env.layout import masked_slice
from pursuit.world.sensing_lidar import UNIT_RAYS

# The observation profile it reads (the guidance block is in every profile; lite is OURS-LITE's).
PROFILE = "lite"


class GuidancePrior(nn.Module):
    """The base command of a residual actor (``model.guidance_prior``) in action units.

    Fly along the guidance direction g (body frame, SPEC §5) at the highest speed the body-frame
    bounds allow, scaled along g so the direction survives saturation, with a yaw rate toward g:

        v = s * v_x_max * g,   s = min(1, min_k bound_k / |v_x_max * g_k|)
        yaw rate = clip(k_psi * atan2(g_y, g_x))

    k_psi (``model.prior_yaw_gain``) is 0 by default: the prior holds its heading. A body-frame
    velocity command computed at one heading and executed at another is rotated by the heading
    turned in between, so under an action delay every turn of the heading also turns the flight
    off the planned leg; only a constant heading makes the command mean the same at any delay
    (docs/planner.md, "Delay"). The learned residual may still turn.

    With ``brake_time`` set, the velocity is then braked on the pursuer's own LiDAR ranges
    (``lidar``, the observation's slice; `braked`): the prior's answer to an action delay it cannot
    observe (docs/planner.md, "Braking").

    It reads only the pursuer's own guidance and LiDAR channels, so it adds no communication. Where
    g is zero (no path) the command is zero. ``command`` is the command; ``forward`` is the earlier
    ``pre_tanh`` form (``model.prior_form``): the command's atanh at ``saturation`` of full scale
    added to a TanhNormal's loc, kept so that checkpoints trained with it load unchanged.
    """

    def __init__(self, guidance: slice, max_speed, yaw_gain: float = 0.0, saturation: float = 0.95,
                 lidar: slice | None = None, lidar_range: float = 30.0, brake_distance: float = 2.2,
                 brake_time: float | None = None):
        super().__init__()
        self.guidance = guidance
        self.register_buffer("bound", torch.as_tensor(max_speed, dtype=torch.float32))
        self.yaw_gain = float(yaw_gain)
        self.saturation = float(saturation)
        if brake_time is not None and lidar is None:
            raise ValueError("the prior's braking reads the LiDAR block; the observation has none")
        self.lidar = lidar if brake_time is not None else None
        self.lidar_range = float(lidar_range)
        self.brake_distance = float(brake_distance)
        self.brake_time = None if brake_time is None else float(brake_time)
        # Body frame, the LiDAR's order; a constant, not in the state dict (checkpoints before the
        # braking have no such key).
        self.register_buffer("rays", UNIT_RAYS.to(torch.float32), persistent=False)

    def command(self, observation: torch.Tensor) -> torch.Tensor:
        """The guidance-following command [..., 4] in [-1, 1], braked when the prior brakes."""
        return self.brake(observation, self.bare_command(observation))

    def bare_command(self, observation: torch.Tensor) -> torch.Tensor:
        """The command before any braking [..., 4] in [-1, 1]."""
        g = observation[..., self.guidance]
        v = g * self.bound[0]
        scale = (self.bound / v.abs().clamp_min(1e-6)).amin(-1, keepdim=True).clamp(max=1.0)
        yaw = (self.yaw_gain * torch.atan2(g[..., 1:2], g[..., 0:1])).clamp(-1.0, 1.0)
        return torch.cat([v * scale / self.bound, yaw], -1)

    def brake(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``action`` [..., 4] with its velocity braked on the observation's LiDAR and clipped to the
        bounds (`braked`); unchanged when the prior does not brake. The yaw rate is kept."""
        if self.lidar is None:
            return action
        ranges = observation[..., self.lidar] * self.lidar_range
        # Outside any bf16 autocast of the update (train.update_dtype): the command the loss
        # reads must be the one the collector sampled around, and braked has a matmul.
        with torch.autocast(device_type=observation.device.type, enabled=False):
            v = braked(action[..., :3].float() * self.bound, ranges.float(), self.rays,
                       self.brake_distance, self.brake_time)
        v = torch.minimum(torch.maximum(v, -self.bound), self.bound)
        return torch.cat([v / self.bound, action[..., 3:]], -1)

    def forward(self, observation: torch.Tensor, loc: torch.Tensor) -> torch.Tensor:
        return loc + torch.atanh(self.command(observation) * self.saturation)


def ray_cover_cos() -> float:
    """cos of the LiDAR's covering radius: the largest angle between any direction and its nearest
    of the 26 rays, reached where a face ray, an edge ray and a corner ray of one octant are equally
    far (27.6 degrees, cos 0.8865). A wall whose normal lies there reads h / 0.8865 on its nearest
    ray at perpendicular distance h, so braking on the readings to shield / 0.8865 keeps every wall
    at least the shield distance away."""
    face = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    edge = torch.tensor([1.0, 1.0, 0.0], dtype=torch.float64) / 2**0.5
    corner = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64) / 3**0.5
    normal = torch.linalg.cross(face - edge, face - corner)
    return float(abs(normal @ face) / normal.norm())


def brake_time(dt: float, delay: int) -> float:
    """Seconds: the braking time constant under which a gap closed at speed gap / time shrinks
    monotonically to zero when every command acts ``delay`` steps late.

    Braking on a gap g with its speed command g / T, a delay of D steps gives
    g(t+1) = g(t) - a g(t-D) with a = dt / T, which has no oscillating solution (the gap closes
    without crossing zero) exactly when its characteristic equation z^(D+1) - z^D + a = 0 has a
    positive root, i.e. a <= D^D / (D+1)^(D+1) (Gyori and Ladas; 0.105 at D = 3: T = 0.95 s at
    dt = 0.1 s). D = 0: T = dt, a step that stops exactly at the gap's end."""
    if delay < 0:
        raise ValueError(f"the braking delay must be >= 0 steps, got {delay}")
    return dt * (delay + 1) ** (delay + 1) / delay ** delay if delay else dt


def braked(v: torch.Tensor, ranges: torch.Tensor, rays: torch.Tensor, distance: float,
           time: float) -> torch.Tensor:
    """Velocity [..., 3] (body frame, m/s) braked on LiDAR ranges [..., R] (m) along unit rays [R, 3].

    1. Along the flight: a return the straight line of v passes within ``distance`` of limits the
       speed to (the path length until within ``distance`` of it) / ``time``; v is scaled by the
       tightest limit, so its direction (the guidance) is kept.
    2. Toward the nearest return (a wall beside the path, a teammate): v's component along that ray
       is cut to (range - distance) / ``time``, so a sideways drift closes on it no faster.
    Both read the pursuer's own LiDAR alone (which sees other pursuers: SPEC §3)."""
    speed = v.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    cos = (v / speed) @ rays.T
    # In place where it can be: the call runs on every pursuer-observation of a rollout.
    room_sq = (1.0 - cos * cos).clamp_min_(0.0).mul_(ranges * ranges).neg_().add_(distance * distance)
    inside = room_sq > 0
    passes = (cos > 0).logical_and_(inside)
    # sqrt(max(room, 0)) with a gradient that stays finite where room is exactly 0: sqrt's slope
    # there is infinite, times the zero that flows back to a ray that limits nothing is NaN, and
    # one such sample turned a training run's every weight into NaN (LOCAL-NO-GATE seed 0,
    # 2026-12-22). The double where keeps the forward bit for bit and gives those rays 0.
    root = torch.where(inside, room_sq.masked_fill(~inside, 1.0).sqrt(), 0.0)
    travel = (ranges * cos).sub_(root).clamp_min_(0.0)
    limit = travel.div_(time).masked_fill_(passes.logical_not_(), 1e9)
    v = v * (limit.amin(-1, keepdim=True) / speed).clamp_(max=1.0)
    nearest_range, nearest = ranges.min(-1, keepdim=True)
    ray = rays[nearest.squeeze(-1)]
    allowed = (nearest_range - distance).clamp_min_(0.0).div_(time)
    excess = ((v * ray).sum(-1, keepdim=True) - allowed).clamp_min_(0.0)
    return v - excess * ray


def prior_arguments(env_config, model_config, blocks) -> tuple[tuple, dict]:
    """The (args, kwargs) of `GuidancePrior` for ``model_config`` (``prior_yaw_gain``,
    ``prior_brake``, ``prior_brake_delay``) over the observation of ``blocks``, with the env's
    bounds, LiDAR range and step; it brakes on readings to the shield distance over
    `ray_cover_cos` (2.48 m at the default 2.2 m). A prior built on this one (baselines.intercept)
    takes the same."""
    guidance = masked_slice(blocks, "guidance")
    if guidance is None:
        raise ValueError(
            f"the guidance follower needs the guidance block; the observation has {list(blocks)}"
        )
    brake = bool(model_config.get("prior_brake", False))
    delay = int(model_config.get("prior_brake_delay", 3))
    kwargs = dict(
        yaw_gain=float(model_config.get("prior_yaw_gain", 0.0)),
        lidar=masked_slice(blocks, "lidar") if brake else None, lidar_range=float(env_config.lidar_range),
        brake_distance=float(env_config.shield_distance) / ray_cover_cos(),
        brake_time=brake_time(float(env_config.dt), delay) if brake else None,
    )
    return (guidance, tuple(float(x) for x in env_config.max_speed)), kwargs


def make_prior(env_config, model_config, blocks) -> GuidancePrior:
    """GUIDANCE's prior for ``model_config`` over the observation of ``blocks`` (`prior_arguments`)."""
    args, kwargs = prior_arguments(env_config, model_config, blocks)
    return GuidancePrior(*args, **kwargs)


class GuidanceFollower(nn.Module):
    """observation [..., obs_dim] -> action [..., 4] in the [-1, 1] action scale: the prior's
    command, the greedy action of an untrained residual actor (``model.prior_form=action``)."""

    def __init__(self, prior: GuidancePrior):
        super().__init__()
        self.prior = prior

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return self.prior.command(observation)


def make_guidance_policy(env_config, blocks, model_config=None) -> TensorDictModule:
    """GUIDANCE as a policy module over the observation of ``blocks`` (reads ("agents",
    "observation"), writes ("agents", "action")). ``model_config`` gives the prior's
    ``prior_yaw_gain``, ``prior_brake`` and ``prior_brake_delay``; None: the bare command (no turn,
    no braking)."""
    if model_config is None:
        model_config = {"prior_yaw_gain": 0.0, "prior_brake": False}
    return TensorDictModule(GuidanceFollower(make_prior(env_config, model_config, blocks)),
                            in_keys=[OBS], out_keys=[ACTION])
