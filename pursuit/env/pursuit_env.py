"""`PursuitEnv`: the batched pursuit-evasion game of SPEC §2-§7 as a TorchRL `EnvBase`.

Glue only: it builds the per-map tables, declares the specs, and translates between tensordicts
and `pursuit.env.game.Game`, where the game logic lives.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from pursuit.env.config import EnvConfig, EnvConfigError, resolve_env_config
from pursuit.env.game import Game
from pursuit.env.keys import ACTION, OBS, REWARD, STATE
from pursuit.env.keys import CHASE_START as CHASE_START_KEY
from pursuit.env.layout import BLOCKS, OBS_DIM, STATE_DIM
from pursuit.env.observation import SKIPPABLE
from pursuit.env.reward import TERMS
from pursuit.env.state import GameState
from pursuit.env.tables import MapTables

AGENT_FLAGS = (
    "capture",
    "in_capture_radius",
    "crash",
    "obstacle_hit",
    "team_hit",
    "shield",
    "visible",
    "alive",
    "nan_action",
)
AGENT_FLOATS = ("distance",) + tuple(f"r_{t}" for t in TERMS)
ENV_FLAGS = ("success", "clean_success", "collision", "timeout")
CHASE_START = CHASE_START_KEY[1]  # ("info", ...): the episode began mid-chase (training's chase starts)
ENV_FLOATS = ("explored_ratio", "team_reward", "episode_return")


class PursuitEnv(EnvBase):
    """4 pursuers chase one evader in a voxel city; E sub-environments stepped as one batch.

    Args:
        config: the ``env`` config node: None (SPEC Stage-5 defaults), an `EnvConfig`, a dict or a
            DictConfig (validated against `EnvConfig`; a bad key raises one `EnvConfigError` line).
        num_envs: number of sub-environments E; ``batch_size = [E]``.
        device: where every tensor lives.
        voxel_map, planner, sensing: optional prebuilt map and tables to share between envs
            (by default they are built from ``config.map``; their tables are cached on disk).
        training_gate: training only (SPEC §7). While a sub-env's visibility gate is closed, its
            guidance ignores sightings (every pursuer heads for its frontier goal); pair it with the
            `VisibilityGate` transform, which zeroes the target blocks by the same rule. Not a
            config key, so no evaluation config can set it; `builders.make_env` sets it in training.
        observed_blocks: the actor-observation blocks this env's readers read (a profile's, as
            ``ObservationMask`` keeps them); the team-coupled blocks outside it (teammates, slot,
            encirclement: a third of the observation's cost, read by no 50-D policy) stay zero.
            None computes every channel. The observation keeps its 83-D layout either way. Only with
            ``critic_state=False``: the state holds every channel of every pursuer.
        critic_state: False leaves ``"state"`` (the centralised critic's 338-D input) at zero, for
            an env no centralised critic reads. `builders.make_env` sets both from the config.
    """

    _batch_locked = True

    def __init__(
        self,
        config: EnvConfig | dict | None = None,
        num_envs: int = 1,
        device="cpu",
        *,
        voxel_map=None,
        planner=None,
        sensing=None,
        training_gate: bool = False,
        observed_blocks=None,
        critic_state: bool = True,
    ):
        cfg = resolve_env_config(config)
        _warn_threads(device)
        if num_envs < 1:
            raise EnvConfigError(f"num_envs must be >= 1, got {num_envs}")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.config = cfg
        self.num_envs = num_envs
        self.n_agents = cfg.num_pursuers
        if voxel_map is None:
            from pursuit.world.maps import load_map

            voxel_map = load_map(cfg.map)
        self.voxel_map = voxel_map
        from pursuit.env.tables import spawn_room_problem

        problem = spawn_room_problem(voxel_map)
        if problem is not None:
            raise EnvConfigError(f"map {voxel_map.meta.get('name', cfg.map)} {problem}; use a larger or "
                                 f"emptier map (pursuit-map preview shows one)")
        if planner is None:
            from pursuit.world.planner import Planner

            planner = Planner(voxel_map, device=self.device)
        if sensing is None:
            from pursuit.world.sensing import Sensing

            sensing = Sensing(
                voxel_map,
                device=self.device,
                lidar_range=cfg.lidar_range,
                visibility_range=cfg.visibility_range,
            )
        tables = MapTables(
            voxel_map,
            cfg.visibility_range,
            cfg.explore_cell_voxels,
            cfg.frontier_cell_voxels,
            device=self.device,
            push_radius=cfg.evader_obstacle_distance,
        )
        self.game = Game(cfg, tables, planner, sensing, self.device)
        self.game.training_gate = bool(training_gate)
        if observed_blocks is not None:
            unknown = [b for b in observed_blocks if b not in BLOCKS]
            if unknown:
                raise EnvConfigError(f"observed_blocks: unknown block(s) {unknown}; known: {list(BLOCKS)}")
            # The critic state holds every pursuer's whole observation, so a read state skips nothing.
            if not critic_state:
                self.game.unobserved = frozenset(b for b in SKIPPABLE if b not in set(observed_blocks))
        self.game.critic_state = bool(critic_state)
        self._rng = torch.Generator(device=self.device)
        self._rng.manual_seed(int(torch.empty((), dtype=torch.int64).random_().item()))
        self._state = None
        # The last observations as plain tensors (not the returned tensordict, which transforms edit
        # in place), to fill the sub-envs that a partial reset keeps.
        self._last_obs: torch.Tensor | None = None
        self._last_critic_state: torch.Tensor | None = None
        self._events: dict | None = None
        self.spawn_block: int | None = None  # repeat_spawns
        # Training only (set_chase_starts): snapshots a share of the reset sub-envs start from.
        self.chase_pool: GameState | None = None
        self.chase_fraction = 0.0
        self.chase_max_steps: int | None = None
        self._make_specs()

    # ----- public helpers -------------------------------------------------------------------
    @property
    def gate_tau(self) -> float | None:
        return self.game.gate_tau

    def set_stage(self, stage: int) -> None:
        """Switch the curriculum stage in place: evader speed, capture radius and gate tau."""
        from pursuit.env.config import STAGES

        if stage not in STAGES:
            raise EnvConfigError(f"stage must be one of {sorted(STAGES)}, got {stage}")
        self.game.set_stage(stage)

    def set_sub_env_params(self, **values) -> None:
        """Per-sub-env evader speed and/or yaw-rate cap (float [num_envs] each; None restores the
        config's): the settings of a sweep share one batch this way (`pursuit.evaluation.evaluate`, packing).
        Kept across `set_stage`; not part of :meth:`episode_state`."""
        for name, value in values.items():
            shape = None if value is None else tuple(torch.as_tensor(value).shape)
            if shape is not None and shape != (self.num_envs,):
                raise EnvConfigError(f"{name} per sub-env needs shape ({self.num_envs},), got {shape}")
        self.game.set_sub_env_params(**values)

    def repeat_spawns(self, block: int | None) -> None:
        """A full reset draws ``block`` episodes and repeats them, block after block, over the
        sub-envs (None: one draw per sub-env). Evaluation packs the settings of a sweep this way, so
        that every setting starts from the same episodes, as when each ran alone from one seed."""
        if block is not None and (block <= 0 or self.num_envs % block):
            raise EnvConfigError(f"repeat_spawns needs a divisor of {self.num_envs} sub-envs, got {block}")
        self.spawn_block = block

    def set_chase_starts(self, pool: GameState | None, fraction: float, max_steps: int | None = None) -> None:
        """Training only: each sub-env a reset spawns starts, with probability ``fraction``, from a
        state drawn uniformly from ``pool`` instead (its episode marked ``chase``, its return
        counted from there; `pursuit.training.chase_starts` takes the snapshots), cut after
        ``max_steps`` steps from the snapshot when given (a truncation, never past env.max_steps).
        None or 0: plain spawns, and the env's random stream is what it was without the option.
        Not part of :meth:`episode_state`; evaluation never sets it."""
        if max_steps is not None and int(max_steps) < 1:
            raise EnvConfigError(f"the chase-start step limit must be >= 1 step or null, got {max_steps}")
        self.chase_max_steps = None if max_steps is None else int(max_steps)
        if pool is not None and pool.batch_size[0] == 0:
            raise EnvConfigError("chase starts need a non-empty pool of snapshots")
        if not 0.0 <= float(fraction) <= 1.0:
            raise EnvConfigError(f"the chase-start fraction must be in [0, 1], got {fraction}")
        self.chase_pool = None if pool is None else pool.to(self.device)
        self.chase_fraction = float(fraction) if pool is not None else 0.0

    def set_evader_mix(self, geodesic_fraction: float | None) -> None:
        """Training only: the first round(fraction x num_envs) sub-envs' evader flees along the
        geodesics (env.evader_policy=geodesic) and the others' is the config's behaviour; None:
        every sub-env's is the config's. Fixed sub-envs rather than a draw per episode: the share
        holds in every batch."""
        if geodesic_fraction is None:
            self.game.geodesic_envs = None
            return
        if not 0.0 <= float(geodesic_fraction) <= 1.0:
            raise EnvConfigError(f"the geodesic evader's share must be in [0, 1], got {geodesic_fraction}")
        count = round(float(geodesic_fraction) * self.num_envs)
        self.game.geodesic_envs = torch.arange(count, device=self.device)

    def _spawn(self, num: int) -> GameState:
        """``num`` fresh episodes: spawns, a ``chase_fraction`` share of them chase starts."""
        fresh = self.game.spawn(num, self._rng)
        if self.chase_pool is None or self.chase_fraction <= 0.0:
            return fresh
        dev = self.device
        chase = torch.rand(num, generator=self._rng, device=dev) < self.chase_fraction
        pick = torch.randint(self.chase_pool.batch_size[0], (num,), generator=self._rng, device=dev)
        idx = chase.nonzero().squeeze(-1)
        if idx.numel():
            starts = self.chase_pool[pick[idx]]
            if self.chase_max_steps is not None:
                starts.step_limit = (starts.step + self.chase_max_steps).clamp(max=self.config.max_steps)
            fresh[idx] = starts
        return fresh

    @property
    def sub_env_params(self) -> dict[str, torch.Tensor]:
        """The per-sub-env game parameters set by :meth:`set_sub_env_params` (name -> [num_envs])."""
        return dict(self.game.sub_env_params)

    def episode_state(self) -> dict[str, torch.Tensor]:
        """The running episodes as plain tensors (a checkpoint stores them, so a resume continues
        them): the game state and the last observations a partial reset keeps. The last step's
        events are left out; only ``render_state`` reads them."""
        self._require_state()
        return {"game": self._state.to_dict(), "last_obs": self._last_obs,
                "last_critic_state": self._last_critic_state}

    def load_episode_state(self, saved: dict) -> None:
        """Continue the episodes of :meth:`episode_state` (same map, same number of sub-envs)."""
        game = {k: v.to(self.device) for k, v in saved["game"].items()}
        # Checkpoints before chase starts (2026-12-24) hold no chase flags: none of theirs is one.
        game.setdefault("chase", torch.zeros(self.num_envs, dtype=torch.bool, device=self.device))
        game.setdefault("step_limit", torch.full((self.num_envs,), self.config.max_steps, dtype=torch.int32,
                                                 device=self.device))
        self._state = GameState(**game, batch_size=[self.num_envs], device=self.device)
        self._last_obs = saved["last_obs"].to(self.device)
        self._last_critic_state = saved["last_critic_state"].to(self.device)
        self._events = None

    def explored_ratio(self) -> torch.Tensor:
        """Explored-space ratio [E] of the current episodes."""
        self._require_state()
        return self._state.explored_ratio

    def render_state(self) -> dict[str, torch.Tensor]:
        """Positions, yaw, goals and the last step's events as CPU tensors (for renderers)."""
        self._require_state()
        s, ev = self._state, self._events or {}
        out = {
            "pursuer_pos": s.pos,
            "pursuer_yaw": s.yaw,
            "pursuer_vel": s.vel,
            "alive": s.alive,
            "evader_pos": s.evader_pos,
            "evader_vel": s.evader_vel,
            "goal": self.game.goal(s),
            "visible": s.visible,
            "seen_pos": s.seen_pos,
            "step": s.step,
            "explored_ratio": s.explored_ratio,
        }
        for k in ("capture", "crash", "shield", "obstacle_hit", "team_hit"):
            if k in ev:
                out[k] = ev[k]
        return {k: v.detach().cpu() for k, v in out.items()}

    @property
    def state(self):
        """The current `GameState` (read-only by convention)."""
        return self._state

    def _require_state(self):
        if self._state is None:
            raise RuntimeError("call env.reset() before reading the game state")

    # ----- specs ----------------------------------------------------------------------------
    def _make_specs(self) -> None:
        e, n, dev = self.num_envs, self.n_agents, self.device
        flag = lambda *shape: Categorical(2, shape=torch.Size(shape), dtype=torch.bool, device=dev)  # noqa: E731
        real = lambda *shape: Unbounded(shape=torch.Size(shape), dtype=torch.float32, device=dev)  # noqa: E731
        agent_info = {k: flag(e, n, 1) for k in AGENT_FLAGS} | {k: real(e, n, 1) for k in AGENT_FLOATS}
        env_info = {k: flag(e, 1) for k in ENV_FLAGS} | {k: real(e, 1) for k in ENV_FLOATS}
        env_info["episode_steps"] = Unbounded(shape=(e, 1), dtype=torch.int64, device=dev)
        env_info[CHASE_START] = flag(e, 1)
        self.observation_spec = Composite(
            agents=Composite(
                observation=real(e, n, OBS_DIM), info=Composite(agent_info, shape=(e, n)), shape=(e, n)
            ),
            state=real(e, STATE_DIM),
            info=Composite(env_info, shape=(e,)),
            shape=(e,),
        )
        self.action_spec = Composite(
            agents=Composite(
                action=Bounded(-1.0, 1.0, shape=(e, n, 4), dtype=torch.float32, device=dev), shape=(e, n)
            ),
            shape=(e,),
        )
        self.reward_spec = Composite(agents=Composite(reward=real(e, n, 1), shape=(e, n)), shape=(e,))
        self.done_spec = Composite(done=flag(e, 1), terminated=flag(e, 1), truncated=flag(e, 1), shape=(e,))

    # ----- tensordict translation -----------------------------------------------------------
    def _output(self, obs, critic_state, events: dict | None, state) -> TensorDict:
        """The output tensordict. Every leaf is a tensor of its own (no views of the game state,
        no two keys sharing storage), because torchrl writes into outputs in place on resets."""
        e, n = self.num_envs, self.n_agents
        dev = self.device
        own = lambda t: t.unsqueeze(-1).clone()  # noqa: E731
        if events is None:  # a reset: no events, zero rewards
            agent_info = {k: torch.zeros(e, n, 1, dtype=torch.bool, device=dev) for k in AGENT_FLAGS}
            agent_info |= {k: torch.zeros(e, n, 1, device=dev) for k in AGENT_FLOATS}
            agent_info["alive"], agent_info["distance"] = own(state.alive), own(state.dist)
            zb = lambda: torch.zeros(e, 1, dtype=torch.bool, device=dev)  # noqa: E731
            env_info = {k: zb() for k in ENV_FLAGS} | {k: torch.zeros(e, 1, device=dev) for k in ENV_FLOATS}
            done = {"done": zb(), "terminated": zb(), "truncated": zb()}
        else:
            agent_info = {k: own(events[k]) for k in AGENT_FLAGS if k != "capture"}
            agent_info["capture"] = events["capture"].view(e, 1, 1).expand(e, n, 1).clone()
            agent_info["distance"] = own(events["distance"])
            agent_info |= {k: own(events["rewards"][k]) for k in AGENT_FLOATS if k.startswith("r_")}
            env_info = {k: own(events[k]) for k in ENV_FLAGS}
            env_info["team_reward"] = own(events["team_reward"])
            env_info["episode_return"] = own(state.episode_return)
            term, trunc = own(events["terminated"]), own(events["truncated"])
            done = {"done": term | trunc, "terminated": term, "truncated": trunc}
        env_info["explored_ratio"] = own(state.explored_ratio)
        env_info["episode_steps"] = state.step.to(torch.int64).unsqueeze(-1)
        env_info[CHASE_START] = own(state.chase)
        agents = TensorDict({"observation": obs, "info": agent_info}, batch_size=[e, n], device=dev)
        if events is not None:
            agents["reward"] = events["rewards"]["reward"].unsqueeze(-1)
        return TensorDict(
            {"agents": agents, "state": critic_state, "info": env_info, **done}, batch_size=[e], device=dev
        )

    # ----- EnvBase ----------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs)
        if self._state is None or mask is None or bool(mask.all()):
            block = self.spawn_block or self.num_envs
            # Evaluation's repeated blocks spawn plainly; a training env may start some mid-chase.
            plain = self.spawn_block is not None
            self._state = self.game.spawn(block, self._rng) if plain else self._spawn(block)
            if block != self.num_envs:  # blocks of the same episodes (see repeat_spawns)
                self._state = self._state[torch.arange(self.num_envs, device=self.device) % block]
            obs, critic_state = self.game.observe(self._state)
            out = self._output(obs, critic_state, None, self._state)
        elif not bool(mask.any()):
            # Nothing to reset: the last observations stand.
            out = self._output(self._last_obs, self._last_critic_state, None, self._state)
        else:
            idx = mask.nonzero().squeeze(-1)
            fresh = self._spawn(idx.numel())
            sub_obs, sub_state = self.game.observe(fresh)
            state = self._state.clone()
            state[idx] = fresh
            self._state = state
            # Observations of the sub-envs kept are their last ones, bit for bit. Their info and done
            # entries read as a reset's (no events); torchrl keeps the caller's values for them.
            out = self._output(
                self._last_obs.index_copy(0, idx, sub_obs),
                self._last_critic_state.index_copy(0, idx, sub_state),
                None,
                state,
            )
        self._last_obs, self._last_critic_state = out[OBS], out[STATE]
        self._events = None
        return out.exclude(REWARD)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        # Detached: the game is not differentiable, and an env.rollout(policy) outside no_grad would
        # otherwise fail in the sensing kernels' out= matmuls.
        action = tensordict.get(ACTION).detach()
        state, lidar, guidance, events = self.game.step(self._state, action, self._rng)
        timer = self.game.timer
        with timer.phase("observation") if timer is not None else _null():
            obs, critic_state = self.game.observe(state, lidar, guidance)
            out = self._output(obs, critic_state, events, state)
        self._state, self._events = state, events
        self._last_obs, self._last_critic_state = obs, critic_state
        return out

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(int(seed))


_THREADS_WARNED = False


def _warn_threads(device) -> None:
    """Warn once per process when the env steps on a CPU with several intra-op threads.

    A step is a few hundred small tensor ops; with more than one intra-op thread each op waits at a
    barrier for its threads, and on cores shared with other processes that wait dominates (the
    step ran 10-30x slower at 2 threads than at 1 on the project's 2-core machine with a second
    process running; docs/performance.md). pursuit's apps set one thread (train.threads, threads);
    a script that builds the env itself gets this line instead of a silent slowdown."""
    global _THREADS_WARNED
    if _THREADS_WARNED or torch.device(device).type != "cpu" or torch.get_num_threads() <= 1:
        return
    _THREADS_WARNED = True
    import warnings

    warnings.warn(
        f"PursuitEnv on CPU with {torch.get_num_threads()} torch threads: its step is many small ops, "
        "which extra intra-op threads slow down (10-30x on a shared machine); call "
        "torch.set_num_threads(1) before building it unless the cores are yours alone",
        RuntimeWarning,
        stacklevel=3,
    )


def _null():
    import contextlib

    return contextlib.nullcontext()
