"""The `env` node of the Hydra config: every setting of the game, with SPEC defaults.

This dataclass is the schema (registered with Hydra's ConfigStore in `pursuit.config`) and the
single source of defaults: `PursuitEnv()` with no config uses exactly these values.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# SPEC §7: evader speed (m/s), capture radius (m), visibility gate tau (None = no gate).
STAGES: dict[int, tuple[float, float, float | None]] = {
    1: (6.0, 12.0, None),
    2: (7.0, 10.0, None),
    3: (8.0, 8.0, 0.45),
    4: (8.5, 8.0, 0.60),
    5: (9.0, 8.0, 0.70),
}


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
    dt: float = 0.1
    max_steps: int = 3000
    evader_policy: str = "repulsive"  # repulsive | geodesic | random
    guidance: str = "geodesic"  # geodesic | euclidean
    credit: str = "cgca"  # cgca | no_gate
    crash_terminates: bool = True
    team_crash_distance: float = 2.0
    shield_distance: float = 3.0
    frontier_period: int = 50  # steps between frontier goal reassignments
    memory_horizon: int = 100  # steps a sighting keeps a pursuer in tracking mode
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
