"""The game as one function of state and action: spawn, step, observe.

`Game` holds what is fixed for a map and a config (tables, planner, sensing, settings); every
method is batched over sub-environments and agents. `PursuitEnv` only translates between
tensordicts and these calls.
"""

from __future__ import annotations

import contextlib
import math
from typing import NamedTuple

import torch

from pursuit.env import dynamics as dyn
from pursuit.env import frontier
from pursuit.env.config import GATE_TIMEOUT_STEPS, EnvConfig, EnvConfigError, step_bound
from pursuit.env.gate_rule import gate_open
from pursuit.env.layout import STATE_DIM
from pursuit.env.observation import ObsScales, build_observation, build_state, tracking_mode
from pursuit.env.phase_timer import PhaseTimer
from pursuit.env.reward import (
    CONTRIB_RANGE,
    capture_quality,
    geodesic_potential,
    largest_angular_gap,
    potential_shaping,
    pursuit_reward,
)
from pursuit.env.spawn_tables import start_tables, team_formation
from pursuit.env.state import GameState
from pursuit.env.tables import MapTables, rows_at

NEVER_SEEN = 1 << 30  # since_seen of a pursuer that has no sighting yet
SPAWN_TRIES = 32  # evader spawn candidates drawn per sub-env (batched rejection sampling)
_NULL = contextlib.nullcontext()
SUB_ENV_PARAMS = ("evader_speed", "yaw_rate_max")  # game parameters a sub-env may hold its own value of


class Moved(NamedTuple):
    """What `Game._move` computes: the pursuers' and the evader's new kinematic state."""

    pos: torch.Tensor
    yaw: torch.Tensor
    vel: torch.Tensor
    acc: torch.Tensor
    yaw_rate: torch.Tensor
    evader_pos: torch.Tensor
    evader_vel: torch.Tensor
    heading: torch.Tensor


class Sensed(NamedTuple):
    """What `Game._sense` computes: LiDAR (with the teammates' bodies), sightings, the collision
    events, distances, capture and who is still flying."""

    lidar: torch.Tensor
    visible: torch.Tensor
    events: dict
    dist: torch.Tensor
    capture: torch.Tensor
    crash: torch.Tensor
    alive: torch.Tensor


class Game:
    def __init__(self, cfg: EnvConfig, tables: MapTables, planner, sensing, device):
        self.cfg = cfg
        self.tables = tables
        self.planner = planner
        self.sensing = sensing
        self.device = torch.device(device)
        self.n = cfg.num_pursuers
        self.max_speed = torch.tensor(cfg.max_speed, dtype=torch.float32, device=self.device)
        self.anchors, self.spawn_offsets = team_formation(tables, cfg.team_spawn_spacing, self.n)
        self.timer: PhaseTimer | None = None
        step_bound(cfg, tables.voxel_size)
        if cfg.collision == "shield" and cfg.shield_distance >= tables.voxel_size:
            # The exact clearance is capped at one voxel edge (MapTables.clearance).
            raise EnvConfigError(
                f"env.shield_distance={cfg.shield_distance} must be under the map's voxel edge "
                f"({tables.voxel_size} m) with env.collision=shield"
            )
        # Training only (PursuitEnv(training_gate=True)): while a sub-env's visibility gate is closed
        # its guidance ignores sightings (SPEC §7), as the gate transform zeroes the target blocks.
        self.training_gate = False
        self.gate_timeout_steps = GATE_TIMEOUT_STEPS
        self._starts = start_tables(tables, cfg, self.anchors, self.spawn_offsets, self._min_angle)
        # Flat lookup of the clear spawn voxels, for the capped evader spawn.
        self._spawn_grid = torch.zeros(math.prod(tables.shape), dtype=torch.bool, device=self.device)
        self._spawn_grid[tables.flat_voxel(tables.voxel_centre(tables.spawn_voxels))[0]] = True
        # What the env's readers need (PursuitEnv's observed_blocks and critic_state): the
        # team-coupled blocks no reader reads are left at zero, and so is an unread critic state.
        self.unobserved: frozenset = frozenset()
        self.critic_state = True
        # Per-sub-env values of the swept game parameters (set_sub_env_params), None: the config's.
        self.sub_env_params: dict[str, torch.Tensor] = {}
        # Training only (PursuitEnv.set_evader_mix): indices of the sub-envs whose evader is the
        # geodesic one while the others' is env.evader_policy; None: every sub-env's is the config's.
        self.geodesic_envs: torch.Tensor | None = None
        # The discount of reward.lambda_shape's F = gamma Phi(s') - Phi(s): the learner's
        # (builders.make_env sets algorithm.gamma); Phi's cap: a walk along every axis of the map.
        self.shaping_gamma = 0.99
        self.potential_cap = float(tables.extent.sum())
        self.set_stage(cfg.stage)

    def set_stage(self, stage: int) -> None:
        self.cfg.stage = stage
        self.evader_speed, self.capture_radius, self.gate_tau = self.cfg.stage_values()
        self.yaw_rate_max = self.cfg.yaw_rate_max
        # [E, 1] where a sub-env has its own value: it broadcasts over agents and xyz alike.
        for name, value in self.sub_env_params.items():
            setattr(self, name, value.unsqueeze(-1))
        self.scales = ObsScales(
            max_speed=self.max_speed,
            yaw_rate_max=self.yaw_rate_max,
            dt=self.cfg.dt,
            memory_horizon=self.cfg.memory_horizon,
            slot_radius=self.capture_radius,
            extent=self.tables.extent,
        )

    def set_sub_env_params(self, **values: torch.Tensor | None) -> None:
        """Give each sub-env its own evader speed and/or yaw-rate cap (float [E]; None drops the
        override), so the settings of a sweep can share one batch (evaluation's packing)."""
        for name, value in values.items():
            if name not in SUB_ENV_PARAMS:
                raise EnvConfigError(f"no per-sub-env game parameter {name!r}; use one of {SUB_ENV_PARAMS}")
            if value is None:
                self.sub_env_params.pop(name, None)
            else:
                self.sub_env_params[name] = torch.as_tensor(value, dtype=torch.float32, device=self.device)
        self.set_stage(self.cfg.stage)

    def _phase(self, name):
        return self.timer.phase(name) if self.timer is not None else _NULL

    # ----- spawn ----------------------------------------------------------------------------
    def spawn(self, num: int, gen: torch.Generator) -> GameState:
        """Fresh episodes for ``num`` sub-envs: the team on its formation (:func:`team_formation`)
        around a random anchor, the evader at a clear voxel's centre at least
        max(evader_spawn_min_distance, 2 x capture radius, 2 voxels) from every pursuer (project
        choices)."""
        t, dev, n = self.tables, self.device, self.n
        cand = t.spawn_voxels
        start = torch.randint(len(self.anchors), (num,), generator=gen, device=dev)
        anchor = t.voxel_centre(self.anchors[start])
        pos = anchor.unsqueeze(-2) + self.spawn_offsets
        explored, explored_ratio, goal_cell = (x[start] for x in self._starts)
        # One heading for the whole team (project choice): the lite profile cannot see teammates,
        # so with a random yaw each, the same body-frame command sends the formation four ways at
        # once (docs/environment.md gives the measured effect).
        yaw = ((torch.rand(num, 1, generator=gen, device=dev) * 2.0 - 1.0) * math.pi).expand(num, n).clone()
        min_gap = max(self.cfg.evader_spawn_min_distance, 2.0 * self.capture_radius, 2.0 * t.voxel_size)
        tries = t.voxel_centre(cand[torch.randint(len(cand), (num, SPAWN_TRIES), generator=gen, device=dev)])
        gap = torch.cdist(tries, pos).amin(-1)  # [num, tries]: to the nearest pursuer
        evader = self._pick_spawn(tries, gap, gap >= min_gap)
        if self.cfg.evader_spawn_max_distance is not None:
            # Candidates drawn in the cube around the team, not map-wide: a 60 m ball holds ~1 % of
            # the free space, which 32 map-wide tries would miss most of the time. A sub-env
            # without a hit keeps its map-wide draw.
            max_gap = max(float(self.cfg.evader_spawn_max_distance), min_gap)
            cube = (torch.rand(num, SPAWN_TRIES, 3, generator=gen, device=dev) * 2.0 - 1.0) * max_gap
            points = anchor.unsqueeze(-2) + cube
            flat, inside = t.flat_voxel(points)
            near = t.voxel_centre(t.voxel_of(points))  # spawns sit at voxel centres, as map-wide ones do
            gap = torch.cdist(near, pos).amin(-1)
            ok = (gap >= min_gap) & (gap <= max_gap) & inside & self._spawn_grid[flat]
            evader = torch.where(ok.any(-1, keepdim=True), self._pick_spawn(near, gap, ok), evader)
        heading = dyn.unit(torch.randn(num, 3, generator=gen, device=dev))
        alive = torch.ones(num, n, dtype=torch.bool, device=dev)
        visible = self.sensing.line_of_sight(pos, evader.unsqueeze(-2).expand_as(pos))
        zeros3 = torch.zeros(num, n, 3, device=dev)
        return GameState(
            pos=pos,
            yaw=yaw,
            vel=zeros3,
            acc=zeros3.clone(),
            yaw_rate=torch.zeros(num, n, device=dev),
            alive=alive,
            evader_pos=evader,
            evader_vel=torch.zeros(num, 3, device=dev),
            evader_heading=heading,
            visible=visible,
            seen_pos=torch.where(visible.unsqueeze(-1), evader.unsqueeze(-2), zeros3),
            seen_vel=zeros3.clone(),
            since_seen=torch.where(visible, 0, NEVER_SEEN).to(torch.int32),
            ever_seen=visible.clone(),
            goal_cell=goal_cell,
            dist=(pos - evader.unsqueeze(-2)).norm(dim=-1),
            explored=explored,
            explored_ratio=explored_ratio,
            step=torch.zeros(num, dtype=torch.int32, device=dev),
            # Spawn voxels are clear and a voxel centre is 3 m from its faces, so no pursuer starts
            # within the default shield distance; with a larger one the first step is an entry.
            in_shield=torch.zeros(num, n, dtype=torch.bool, device=dev),
            crashed_ever=torch.zeros(num, dtype=torch.bool, device=dev),
            episode_return=torch.zeros(num, device=dev),
            chase=torch.zeros(num, dtype=torch.bool, device=dev),
            step_limit=torch.full((num,), self.cfg.max_steps, dtype=torch.int32, device=dev),
            batch_size=[num],
        )

    @staticmethod
    def _pick_spawn(tries: torch.Tensor, gap: torch.Tensor, ok: torch.Tensor) -> torch.Tensor:
        """The first acceptable try [num, 3]; the one farthest from the team (largest ``gap``)
        where none is."""
        pick = torch.where(ok.any(-1), ok.to(torch.int8).argmax(-1), gap.argmax(-1))
        return tries.gather(-2, pick.view(-1, 1, 1).expand(-1, 1, 3)).squeeze(-2)

    @property
    def _min_angle(self) -> float:
        return math.radians(self.cfg.frontier_min_angle_deg)

    # ----- sensing and guidance -------------------------------------------------------------
    def lidar(self, state: GameState) -> torch.Tensor:
        """The observed LiDAR [E, N, 26]: obstacles, and the other live pursuers when
        ``lidar_sees_pursuers`` (SPEC §3)."""
        return self._with_bodies(self.sensing.lidar(state.pos, state.yaw), state.pos, state.yaw, state.alive)

    def _with_bodies(self, lidar, pos, yaw, alive):
        if not self.cfg.lidar_sees_pursuers:
            return lidar
        return torch.minimum(lidar, self.sensing.body_ranges(pos, yaw, alive))

    def gate_closed(self, state: GameState) -> torch.Tensor | None:
        """bool [E]: the training visibility gate withholds sightings (explored ratio <= tau and
        fewer than `gate_timeout_steps` steps, the rule of `VisibilityGate`); None when no gate."""
        if not self.training_gate or self.gate_tau is None:
            return None
        opened = gate_open(state.explored_ratio, state.step, self.gate_tau, self.gate_timeout_steps,
                           state.chase)
        return ~opened

    def goal(self, state: GameState) -> torch.Tensor:
        """World goal [E, N, 3]: own last sighting while tracking, else the frontier goal (SPEC §5).
        Under a closed training gate every pursuer searches, as if it had never seen the evader."""
        frontier_goal = rows_at(self.tables.goal_points, state.goal_cell)
        tracking = tracking_mode(state, self.cfg.memory_horizon)
        closed = self.gate_closed(state)
        if closed is not None:
            tracking = tracking & ~closed.unsqueeze(-1)
        return torch.where(tracking.unsqueeze(-1), state.seen_pos, frontier_goal)

    def guidance(self, state: GameState) -> torch.Tensor:
        """World-frame unit guidance [E, N, 3] toward the goal: geodesic first leg or straight line."""
        goal = self.goal(state)
        if self.cfg.guidance == "geodesic":
            return self.planner.direction(state.pos, goal, gain=self.cfg.centring_gain,
                                          length=self.cfg.centring_length, power=self.cfg.centring_power)
        return self.planner.euclidean_direction(state.pos, goal)

    def observe(self, state: GameState, lidar=None, guidance=None):
        """(actor observations [E, N, 83], critic state [E, 338])."""
        lidar = self.lidar(state) if lidar is None else lidar
        guidance = self.guidance(state) if guidance is None else guidance
        obs = build_observation(state, lidar, guidance, self.scales, self.unobserved)
        if not self.critic_state:
            return obs, obs.new_zeros(obs.shape[0], STATE_DIM)
        return obs, build_state(obs, state, self.scales)

    def potential(self, state: GameState) -> torch.Tensor:
        """Phi [E, N] of reward.lambda_shape: minus its weight x the geodesic metres from each
        pursuer to the evader (or the team's nearest: env.shaping_potential)."""
        evader = state.evader_pos.unsqueeze(-2).expand_as(state.pos)
        geodesic = self.planner.distance(state.pos, evader)
        return geodesic_potential(geodesic, state.alive, self.cfg.reward.lambda_shape,
                                  self.cfg.shaping_potential, self.potential_cap)

    # ----- step -----------------------------------------------------------------------------
    def _evader_velocity(self, s: GameState, gen: torch.Generator):
        vel, heading = self._evader_velocity_of(self.cfg.evader_policy, s, gen)
        idx = self.geodesic_envs
        if idx is not None and self.cfg.evader_policy != "geodesic" and idx.numel():
            # The mixed sub-envs' evaders flee along the geodesics; the wander heading they keep
            # is unused by that behaviour. (The noise above is drawn for every sub-env, so the
            # stream does not depend on the mix.)
            sub = s[idx]
            geo = dyn.evader_geodesic(self.tables, self.planner, sub.evader_pos, sub.pos, sub.alive,
                                      speed=self._sub(self.evader_speed, idx), dt=self.cfg.dt)
            vel = vel.index_copy(0, idx, geo)
        return vel, heading

    @staticmethod
    def _sub(value, idx):
        """A game parameter for the sub-envs ``idx``: a per-sub-env [E, 1] value indexed, a scalar kept."""
        return value[idx] if torch.is_tensor(value) and value.ndim else value

    def _evader_velocity_of(self, policy: str, s: GameState, gen: torch.Generator):
        cfg = self.cfg
        if policy == "geodesic":
            vel = dyn.evader_geodesic(
                self.tables, self.planner, s.evader_pos, s.pos, s.alive, speed=self.evader_speed, dt=cfg.dt
            )
            return vel, s.evader_heading
        noise = torch.randn(s.evader_pos.shape, generator=gen, device=self.device)
        if policy == "random":
            return dyn.evader_random(s.evader_heading, noise, speed=self.evader_speed)
        return dyn.evader_repulsive(
            s.evader_pos,
            s.pos,
            s.visible & s.alive,
            s.evader_heading,
            self.tables.push_at(s.evader_pos),
            noise,
            speed=self.evader_speed,
        )

    def _explore(self, s: GameState, pos, alive, step):
        """Explored masks and ratios after this step. Project choice: a sub-env adds its pursuers'
        coverage every ``explore_period`` steps (staggered by its step count), as pursuers move
        under a metre per step against 60 m of range and 18 m cells; ratios are recounted only
        for the sub-envs whose mask grew."""
        t, period = self.tables, self.cfg.explore_period
        due = (step % period == 0).nonzero().squeeze(-1)
        rows = frontier.cover_rows(t, pos[due], alive[due])
        explored = s.explored.index_copy(0, due, frontier.add_coverage(s.explored[due], rows))
        grew = (explored != s.explored).any(-1).nonzero().squeeze(-1)
        ratio = s.explored_ratio
        if grew.numel():
            ratio = ratio.index_copy(0, grew, t.explored_ratio(explored[grew]))
        gain = None
        if self.cfg.reward.lambda_explore:  # the opt-in exploration bonus (not SPEC §6)
            own = frontier.own_coverage_gain(t, s.explored[due], s.explored_ratio[due], rows)
            gain = torch.zeros_like(s.dist).index_copy(0, due, own)
        return explored, ratio, gain

    def step(self, s: GameState, action: torch.Tensor, gen: torch.Generator):
        """Advance every sub-env one step. Returns (new state, lidar, guidance, events dict).

        Four phases, each a method: move (the pursuers' kinematics, the evader's behaviour),
        sense (LiDAR, sightings, collisions and capture), remember (each pursuer's memory of its
        sightings, the team's explored mask, the frontier goals: the new state), reward and done."""
        # A NaN action component is read as 0 (no command on that axis) and flagged, so a diverged
        # policy cannot poison a sub-env's state; elementwise, no host sync. ±inf is clipped below.
        nan_action = action.isnan().any(-1)
        action = action.nan_to_num(nan=0.0, posinf=1.0, neginf=-1.0)
        moved = self._move(s, action, gen)
        sensed = self._sense(s, moved)
        new, explore_gain = self._remember(s, moved, sensed)
        with self._phase("guidance"):
            guidance = self.guidance(new)
        with self._phase("reward"):
            done = self._reward_and_done(s, new, moved, sensed, explore_gain)
        alive0, dist, capture = s.alive, sensed.dist, sensed.capture
        events = {
            "capture": capture,
            "in_capture_radius": (dist <= self.capture_radius) & alive0,
            "crash": sensed.crash,
            "obstacle_hit": sensed.events["obstacle_hit"],
            "team_hit": sensed.events["team_hit"],
            "shield": sensed.events["shield"],
            "visible": sensed.visible,
            "alive": sensed.alive,
            "nan_action": nan_action,
            "distance": dist,
            "rewards": done["rewards"],
            "team_reward": done["team_reward"],
            "terminated": done["terminated"],
            "truncated": done["truncated"],
            "success": capture,
            "clean_success": capture & ~new.crashed_ever,
            "collision": done["crash_end"] & ~capture,
            "timeout": done["truncated"],
        }
        return new, sensed.lidar, guidance, events

    def _move(self, s: GameState, action: torch.Tensor, gen: torch.Generator) -> Moved:
        """The pursuers' kinematics under ``action`` and the evader's move by its behaviour."""
        cfg = self.cfg
        with self._phase("dynamics"):
            pos, yaw, vel, yaw_rate = dyn.pursuer_kinematics(
                s.pos, s.yaw, action, s.alive, self.max_speed, self.yaw_rate_max, cfg.dt
            )
            acc = (vel - s.vel) / cfg.dt
            ev_vel_wanted, heading = self._evader_velocity(s, gen)
            ev_pos, ev_vel = dyn.move_evader(self.tables, s.evader_pos, ev_vel_wanted, cfg.dt)
            # A walled-in evader draws a fresh wander heading instead of pushing into the wall.
            stuck = ev_vel.norm(dim=-1, keepdim=True) < 0.5 * self.evader_speed
            fresh = dyn.unit(torch.randn(heading.shape, generator=gen, device=self.device))
            heading = torch.where(stuck, fresh, heading)
        return Moved(pos, yaw, vel, acc, yaw_rate, ev_pos, ev_vel, heading)

    def _sense(self, s: GameState, m: Moved) -> Sensed:
        """LiDAR and sightings at the new positions, then collisions and capture (the shield reads
        the obstacles alone: it is SPEC §6's obstacle clearance); the observation's LiDAR also
        returns the teammates still flying after the step."""
        cfg, alive0 = self.cfg, s.alive
        with self._phase("sensing"):
            lidar = self.sensing.lidar(m.pos, m.yaw)
            visible = self.sensing.line_of_sight(m.pos, m.evader_pos.unsqueeze(-2).expand_as(m.pos)) & alive0
        with self._phase("dynamics"):
            ev = dyn.pursuer_events(
                self.tables, m.pos, m.vel, alive0, lidar.amin(-1) * cfg.lidar_range,
                team_crash_distance=cfg.team_crash_distance, shield_distance=cfg.shield_distance,
                collision=cfg.collision, was_in_shield=s.in_shield if cfg.shield_event == "entry" else None,
            )
            dist, capture = dyn.capture_flags(m.pos, m.evader_pos, alive0, self.capture_radius)
            crash = ev["crash"]
            alive = alive0 & ~crash
        with self._phase("sensing"):
            lidar = self._with_bodies(lidar, m.pos, m.yaw, alive)
        return Sensed(lidar, visible, ev, dist, capture, crash, alive)

    def _remember(self, s: GameState, m: Moved, z: Sensed) -> tuple[GameState, torch.Tensor | None]:
        """The new state: each pursuer's own memory of its sightings (zero communication), the
        team's explored mask and ratio, the frontier goals that are due. Also the coverage gain of
        ``reward.lambda_explore`` (None when it is 0)."""
        cfg, t = self.cfg, self.tables
        with self._phase("dynamics"):
            vis3 = z.visible.unsqueeze(-1)
            since = torch.where(z.visible, 0, (s.since_seen + 1).clamp(max=NEVER_SEEN))
        with self._phase("guidance"):
            step = s.step + 1
            explored, ratio, explore_gain = self._explore(s, m.pos, s.alive, step)
            goal_cell = s.goal_cell
            due = frontier.goals_due(t, m.pos, z.alive, goal_cell, step, period=cfg.frontier_period,
                                     reach=cfg.frontier_reach_distance)
            idx = due.nonzero().squeeze(-1)
            if idx.numel():
                assigned = frontier.assign_goals(t, m.pos[idx], z.alive[idx], explored[idx],
                                                 min_angle=self._min_angle)
                goal_cell = goal_cell.index_copy(0, idx, assigned)
            new = GameState(
                pos=m.pos,
                yaw=m.yaw,
                vel=m.vel,
                acc=m.acc,
                yaw_rate=m.yaw_rate,
                alive=z.alive,
                evader_pos=m.evader_pos,
                evader_vel=m.evader_vel,
                evader_heading=m.heading,
                visible=z.visible,
                seen_pos=torch.where(vis3, m.evader_pos.unsqueeze(-2), s.seen_pos),
                seen_vel=torch.where(vis3, m.evader_vel.unsqueeze(-2), s.seen_vel),
                since_seen=since.to(torch.int32),
                ever_seen=s.ever_seen | z.visible,
                goal_cell=goal_cell,
                dist=z.dist,
                explored=explored,
                explored_ratio=ratio,
                step=step,
                in_shield=z.events["in_shield"],
                crashed_ever=s.crashed_ever | z.crash.any(-1),
                episode_return=s.episode_return,
                chase=s.chase,
                step_limit=s.step_limit,
                batch_size=s.batch_size,
            )
        return new, explore_gain

    def _reward_and_done(self, s: GameState, new: GameState, m: Moved, z: Sensed, explore_gain) -> dict:
        """SPEC §6's per-agent reward (plus the optional geodesic shaping), the team's reward, the
        episode return (written into ``new``), termination and truncation."""
        cfg, alive0 = self.cfg, s.alive
        rel = m.pos - m.evader_pos.unsqueeze(-2)
        around = alive0 & (z.dist <= CONTRIB_RANGE)
        gap = largest_angular_gap(torch.atan2(rel[..., 1], rel[..., 0]), around)
        quality = capture_quality(gap, alive0.sum(-1))
        ev = z.events
        rew = pursuit_reward(
            s.dist, z.dist, alive0, z.capture, quality, ev["obstacle_hit"], ev["team_hit"], ev["shield"],
            ev["impact"], explore_gain, dt=cfg.dt, capture_radius=self.capture_radius, weights=cfg.reward,
            credit=cfg.credit,
        )
        crash_end = (z.crash.any(-1) & cfg.crash_terminates) | ~z.alive.any(-1)
        terminated = z.capture | crash_end
        if cfg.reward.lambda_shape:
            shaped = potential_shaping(self.potential(s), self.potential(new), terminated, alive0,
                                       self.shaping_gamma)
            rew["r_shape"] = shaped
            rew["reward"] = rew["reward"] + shaped
        team_reward = rew["reward"].sum(-1) / alive0.sum(-1).clamp(min=1)
        new.episode_return = s.episode_return + team_reward
        truncated = (new.step >= s.step_limit.clamp(max=cfg.max_steps)) & ~terminated
        return {"rewards": rew, "team_reward": team_reward, "terminated": terminated,
                "truncated": truncated, "crash_end": crash_end}
