"""The `env` node of the Hydra config: every setting of the game, with SPEC defaults.

This dataclass is the schema (registered with Hydra's ConfigStore in `pursuit.config`) and the
single source of defaults: `PursuitEnv()` with no config uses exactly these values.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from pursuit.errors import PursuitError

# SPEC §7: evader speed (m/s), capture radius (m), visibility gate tau (None = no gate).
STAGES: dict[int, tuple[float, float, float | None]] = {
    1: (6.0, 12.0, None),
    2: (7.0, 10.0, None),
    3: (8.0, 8.0, 0.45),
    4: (8.5, 8.0, 0.60),
    5: (9.0, 8.0, 0.70),
}

# SPEC §7: the visibility gate opens at the latest after this many episode steps.
GATE_TIMEOUT_STEPS = 1500


@dataclass
class RewardConfig:
    """Weights of SPEC §6. The values are project choices (the paper gives none); see
    docs/environment.md for why each has its size."""

    lambda_dir: float = 0.1  # per metre of closing; a full-speed approach earns ~0.08 per step
    lambda_cap: float = 10.0  # team capture bonus, split by the CGCA shares
    lambda_qual: float = 2.0  # capture quality (encirclement), paid at capture
    lambda_col: float = 1.0  # obstacle hit, teammate hit, shield trigger (per event)
    lambda_imp: float = 1.0  # impact speed / 8 m/s on a crash
    lambda_lazy: float = 0.005  # within 60 m and not closing
    # The coverage term (docs/spec.md §6): per unit of explored-space ratio that a pursuer's own
    # coverage adds to the team's explored mask. 0 here, the paper's equation exactly; pursuit-train
    # sets it for every learned baseline (conf/config.yaml), since the paper's terms pay nothing
    # beyond 80 m of the evader and nothing in them rewards search (docs/training.md).
    lambda_explore: float = 0.0
    # Potential-based shaping (reward.potential_shaping; a project option, not SPEC §6): Phi =
    # -lambda_shape x the geodesic metres to the evader, per pursuer or for the team's nearest
    # (env.shaping_potential), gamma the algorithm's. 0: none. When used, 0.1, lambda_dir's size
    # per metre (the rule: a metre of geodesic closing pays what a metre of straight closing does).
    lambda_shape: float = 0.0
    alpha_p: float = 1.0
    alpha_v: float = 0.1
    alpha_r: float = 1.0
    d0: float = 20.0
    eps: float = 1e-6


@dataclass
class EnvConfig:
    map: str = "stage5"  # "stage5", a zero-shot name ("canyon_0.08" … "canyon_0.24"), "tiny", or a .npz path
    stage: int = 5  # curriculum stage 1-5: sets evader speed and capture radius unless given below
    num_pursuers: int = 4
    evader_speed: float | None = None  # m/s; None takes the stage's
    capture_radius: float | None = None  # m; None takes the stage's
    yaw_rate_max: float = 0.8  # rad/s, omega-bar
    max_speed: tuple[float, float, float] = (8.0, 4.0, 3.0)  # body-frame |v_x|, |v_y|, |v_z| bounds
    visibility_range: float = 60.0
    lidar_range: float = 30.0
    # SPEC §3, a project choice: the LiDAR returns the nearest obstacle or other live pursuer in
    # each ray's sector. False is the earlier sensor (obstacles only), which checkpoints trained
    # before 2026-12-21 were trained on and are evaluated on (builders.config_from_yaml).
    lidar_sees_pursuers: bool = True
    dt: float = 0.1
    max_steps: int = 3000
    evader_policy: str = "repulsive"  # repulsive | geodesic | random
    guidance: str = "geodesic"  # geodesic | euclidean
    # How the geodesic guidance pulls a pursuer back onto its path's centre line (docs/planner.md,
    # "Delay"). centring_length > 0 (m): the saturating pull, the lateral fraction of the speed
    # tanh(|e| / length) at an offset e; 0: the linear pull unit(h + centring_gain e), the rule
    # before 2026-12-21 (gain 1/m). Project choice by a rule (SPEC §10, stable under delay): the
    # slope at the centre line, 1 / length, is the linear gain 0.5/m that keeps the loop stable
    # at a two-step delay (its slowest mode 0.882 a step, GUIDANCE 0.750 there), and at large
    # offsets the pull saturates as the old one did, so the turns keep their geometry: 2.0 m.
    centring_gain: float = 1.0
    centring_length: float = 2.0
    centring_power: float = 1.0  # the saturating pull's lateral fraction: tanh((|e| / length) ** power)
    credit: str = "cgca"  # cgca | no_gate
    # reward.lambda_shape's potential: each pursuer's own geodesic distance to the evader, or the
    # team's nearest (the same for every pursuer): own | nearest.
    shaping_potential: str = "own"
    crash_terminates: bool = True
    team_crash_distance: float = 2.0
    # What a collision is (docs/environment.md, "Collisions"): "shield" (the paper's unified term:
    # an obstacle hit, a teammate hit, or an exact clearance under shield_distance) or "voxel" (the
    # earlier reading: only entering an occupied voxel or a teammate hit; the shield a penalty).
    collision: str = "shield"
    # m. Project choice by a geometric rule: half a voxel (a voxel centre beside a wall is 3.0 m
    # from it) minus one step at full forward speed (8 m/s x 0.1 s), 3.0 - 0.8 = 2.2 m, so a
    # pursuer on a voxel centre line beside a wall is a whole step away from a trigger.
    shield_distance: float = 2.2
    # With collision: voxel, when the shield counts as an event (1_shield of SPEC §6): "inside",
    # every step a pursuer is within shield_distance (LiDAR minimum); "entry", only the onset.
    # With collision: shield a trigger ends the pursuer's flight, so both read the same.
    shield_event: str = "inside"
    frontier_period: int = 50  # steps between frontier goal reassignments
    memory_horizon: int = 100  # steps a sighting keeps a pursuer in tracking mode
    # Project choices of the env helper (docs/environment.md explains each):
    frontier_min_angle_deg: float = 45.0  # angular suppression between teammates' goal bearings
    frontier_reach_distance: float = 12.0  # m: a goal this close counts as reached -> reassign
    explore_cell_voxels: int = 3  # edge of the coarse exploration cells, in voxels (3 -> 18 m)
    frontier_cell_voxels: int = 6  # edge of the frontier goal cells, in voxels (6 -> 36 m)
    explore_period: int = 4  # steps between explored-mask updates of a sub-env
    team_spawn_spacing: float = 24.0  # m: side of the team's starting square (pursuers in 4 clear voxels)
    evader_spawn_min_distance: float = 12.0  # m (2 voxels, SPEC); raised to 2 x capture radius
    # m: the evader spawns at most this far from the nearest pursuer; None: anywhere (a curriculum
    # knob; docs/environment.md has the measured effect of 60 m at Stage 1)
    evader_spawn_max_distance: float | None = None
    evader_obstacle_distance: float = 12.0  # m: the repulsive evader pushes off obstacles nearer
    reward: RewardConfig = field(default_factory=RewardConfig)

    def stage_values(self) -> tuple[float, float, float | None]:
        """(evader speed, capture radius, gate tau) after applying overrides to the stage table."""
        if self.stage not in STAGES:
            raise ValueError(f"env.stage must be one of {sorted(STAGES)}, got {self.stage}")
        speed, radius, tau = STAGES[self.stage]
        return (
            speed if self.evader_speed is None else float(self.evader_speed),
            radius if self.capture_radius is None else float(self.capture_radius),
            tau,
        )


class EnvConfigError(PursuitError):
    """An env setting that cannot be used; the message names the key and what is allowed."""


_CHOICES = {
    "evader_policy": ("repulsive", "geodesic", "random"),
    "guidance": ("geodesic", "euclidean"),
    "credit": ("cgca", "no_gate"),
    "shaping_potential": ("own", "nearest"),
    "shield_event": ("inside", "entry"),
    "collision": ("shield", "voxel"),
}


def resolve_env_config(config: EnvConfig | dict | DictConfig | None) -> EnvConfig:
    """An `EnvConfig` from None (SPEC defaults), an EnvConfig, a dict or a DictConfig.

    Dicts and DictConfigs are merged onto the schema, so a misspelt key or a wrongly typed value
    raises one `EnvConfigError` line naming it."""
    if config is None:
        cfg = EnvConfig()
    elif isinstance(config, EnvConfig):
        cfg = config
    elif isinstance(config, dict | DictConfig):
        try:
            merged = OmegaConf.merge(OmegaConf.structured(EnvConfig), config)
            cfg = OmegaConf.to_object(merged)
        except OmegaConfBaseException as err:
            first = str(err).splitlines()[0]
            key = getattr(err, "full_key", None)
            where = f"env.{key}: " if key else ""
            raise EnvConfigError(
                f"bad env config: {where}{first}; see pursuit/env/config.py for the keys"
            ) from None
    else:
        raise EnvConfigError(
            f"env config must be None, an EnvConfig, a dict or a DictConfig, got {type(config)}"
        )
    _validate(cfg)
    return cfg


def first_non_finite(node, prefix: str = "") -> tuple[str, float] | None:
    """(dotted key, value) of the first NaN or ±inf float in a nested config (dataclass, dict,
    DictConfig, list), or None. One structural check instead of a special case per setting."""
    if dataclasses.is_dataclass(node) and not isinstance(node, type):
        node = {f.name: getattr(node, f.name) for f in dataclasses.fields(node)}
    elif isinstance(node, DictConfig):
        node = OmegaConf.to_container(node, resolve=True)
    if isinstance(node, dict):
        items = node.items()
    else:
        items = enumerate(node) if isinstance(node, list | tuple) else ()
    for key, value in items:
        name = f"{prefix}[{key}]" if isinstance(key, int) else (f"{prefix}.{key}" if prefix else str(key))
        if isinstance(value, float) and not math.isfinite(value):
            return name, value
        if isinstance(value, dict | list | tuple | DictConfig) or (
            dataclasses.is_dataclass(value) and not isinstance(value, type)
        ):
            found = first_non_finite(value, name)
            if found is not None:
                return found
    return None


# Ranges of the numeric settings beyond "positive", each with the reason that sets it: a value
# outside would run, but not the game (or not on this machine). (low, high, unit, reason); a
# bound of None is open. The per-step bound (step_bound below) needs the map's voxel edge.
BOUNDS: dict[str, tuple[float | None, float | None, str, str]] = {
    "dt": (0.01, 0.5, "s", "the sensing and the collision test run once a step: beyond 0.5 s a pursuer "
           "at 8 m/s moves over half a voxel between them; below 10 ms (a flight controller's outer "
           "loop) the closing speeds divide by nearly nothing"),
    "yaw_rate_max": (None, 2 * math.pi, "rad/s", "one turn a second, beyond any quadrotor's yaw rate"),
    "lidar_range": (None, 60.0, "m", "twice the paper's 30 m; the ray tables grow with the cube of the "
                    "range"),
    "visibility_range": (None, 120.0, "m", "twice the paper's 60 m; the line-of-sight tables grow with "
                         "the cube of the range"),
    "max_steps": (None, 100_000, "steps", "10,000 s of flight at dt 0.1 s; an evaluation batch runs as "
                  "long as its longest episode"),
    "team_crash_distance": (None, 6.0, "m", "pursuers spawn in distinct voxels, one voxel edge (6 m) "
                            "apart, so a larger distance is a crash at the first step"),
    "capture_radius": (None, 60.0, "m", "a capture is within sight: the 60 m visibility range of SPEC §3"),
    "evader_speed": (0.0, None, "m/s", "a speed is not negative; speed x dt is capped at half a voxel edge"),
    "evader_spawn_min_distance": (0.0, 120.0, "m", "twice the visibility range: the evader starts "
                                  "where a search can find it"),
    "team_spawn_spacing": (6.0, 60.0, "m", "four pursuers need distinct voxels (6 m), and a team starts "
                           "together, within the 60 m visibility range"),
    "evader_obstacle_distance": (0.0, 30.0, "m", "the evader senses obstacles as far as a pursuer's "
                                 "30 m LiDAR; its table grows with the cube of the distance"),
    "frontier_reach_distance": (0.0, 60.0, "m", "a frontier goal is reached within sight, the 60 m "
                                "visibility range"),
}
# Every reward weight is >= 0: the sign of each term is in SPEC §6's equation.
REWARD_WEIGHTS = ("lambda_dir", "lambda_cap", "lambda_qual", "lambda_col", "lambda_imp", "lambda_lazy",
                  "lambda_explore", "lambda_shape", "alpha_p", "alpha_v", "alpha_r")


def _check_bounds(cfg: EnvConfig) -> None:
    for key, (low, high, unit, reason) in BOUNDS.items():
        value = getattr(cfg, key)
        if value is None:
            continue
        if (low is not None and value < low) or (high is not None and value > high):
            lo = "" if low is None else f">= {low:g} "
            hi = "" if high is None else f"<= {high:g} "
            raise EnvConfigError(
                f"env.{key}={value:g} is out of range: it must be {lo}{'and ' if lo and hi else ''}{hi}"
                f"{unit} ({reason}); pass a value in that range"
            )
    for key in REWARD_WEIGHTS:
        if getattr(cfg.reward, key) < 0:
            raise EnvConfigError(
                f"env.reward.{key}={getattr(cfg.reward, key):g} must be >= 0 (the sign of each "
                f"term is in the reward's equation, docs/spec.md §6); pass a non-negative weight"
            )


def step_bound(cfg: EnvConfig, voxel_size: float) -> None:
    """One step moves no body more than half a voxel edge: the collision test reads the position
    after each step, so a longer step could pass a one-voxel wall (and a free evader that cannot
    find a legal step freezes). Raises one `EnvConfigError` line naming the setting."""
    speed, _, _ = cfg.stage_values()
    limit = voxel_size / 2.0
    for name, value in (("evader_speed", speed), ("max_speed", max(cfg.max_speed))):
        if value * cfg.dt > limit:
            raise EnvConfigError(
                f"env.{name}={value:g} m/s x env.dt={cfg.dt:g} s moves {value * cfg.dt:g} m a step, over "
                f"half the map's {voxel_size:g} m voxel edge; keep speed x dt <= {limit:g} m "
                f"(e.g. env.{name}<={limit / cfg.dt:g})"
            )


def _validate(cfg: EnvConfig) -> None:
    bad = first_non_finite(cfg, "env")
    if bad is not None:
        raise EnvConfigError(f"{bad[0]}={bad[1]} is not a finite number; pass a real value")
    for key, allowed in _CHOICES.items():
        if getattr(cfg, key) not in allowed:
            raise EnvConfigError(f"env.{key} must be one of {list(allowed)}, got {getattr(cfg, key)!r}")
    if cfg.stage not in STAGES:
        raise EnvConfigError(f"env.stage must be one of {sorted(STAGES)}, got {cfg.stage}")
    if cfg.num_pursuers != 4:
        raise EnvConfigError(
            f"env.num_pursuers must be 4 (the 83-D layout has a 4-way ID and 3 teammates), "
            f"got {cfg.num_pursuers}"
        )
    if len(cfg.max_speed) != 3 or min(cfg.max_speed) <= 0:
        raise EnvConfigError(
            f"env.max_speed must be 3 positive speeds (v_x, v_y, v_z), got {list(cfg.max_speed)}"
        )
    positive = (
        "yaw_rate_max",
        "visibility_range",
        "lidar_range",
        "dt",
        "max_steps",
        "frontier_period",
        "memory_horizon",
        "explore_cell_voxels",
        "frontier_cell_voxels",
        "shield_distance",
        "team_crash_distance",
        "centring_gain",
    )
    if cfg.centring_length < 0:
        raise EnvConfigError(
            f"env.centring_length must be >= 0 m (0: the linear pull), got {cfg.centring_length}"
        )
    if not cfg.centring_power >= 1:
        raise EnvConfigError(f"env.centring_power must be >= 1 (1: tanh(|e| / length)), "
                             f"got {cfg.centring_power}")
    for key in positive:
        if not getattr(cfg, key) > 0:
            raise EnvConfigError(f"env.{key} must be positive, got {getattr(cfg, key)}")
    if cfg.evader_spawn_max_distance is not None and cfg.evader_spawn_max_distance <= 0:
        raise EnvConfigError(
            f"env.evader_spawn_max_distance must be positive (null: anywhere), "
            f"got {cfg.evader_spawn_max_distance}"
        )
    _check_bounds(cfg)
    speed, radius, _ = cfg.stage_values()
    if speed < 0 or radius <= 0:
        raise EnvConfigError(
            f"env.evader_speed must be >= 0 and env.capture_radius > 0, got {speed}, {radius}"
        )
