"""Chase starts: training episodes that begin mid-chase, from snapshots of the prior's own rollouts.

At Stage 5 a training episode is mostly search: 3,000 steps at most, the first ~1,500 with the
target channels gated, so 2.5 M frames held about 25 captures and PPO learned the shaping terms,
not the chase (docs/notes/2026-12-24-learning-signal.md). ``train.chase_starts.fraction`` of the
episodes a reset begins start instead from a state the prior's own rollout reached: the actor's
prior (``model.prior``, flown greedily, as an untrained residual actor flies) on an ungated copy
of the training env, the game state taken at the step on which the team first sees the evader.
The snapshot is the whole game state (positions, velocities, the evader, every pursuer's memory
of its sightings, the explored mask and the frontier goals, the step count), so what the
observation shows is what those pursuers had seen; its return starts at zero and its training
gate is open (`pursuit.env.game.Game.gate_closed`: they have seen the evader). A project choice
(docs/spec.md), training only: evaluation builds its env without it and its spawns are unchanged.

The pool is rebuilt at every stage (the evader's speed and behaviour are the stage's), from a
generator seeded by the run's seed and the stage, so a resumed run rebuilds the same pool.
"""

from __future__ import annotations

import sys
import time

import torch

from pursuit.baselines.priors import make_prior
from pursuit.config import observation_blocks
from pursuit.env.keys import ACTION, OBS
from pursuit.env.state import GameState
from pursuit.training.builders import make_env, set_stage

POOL_ENVS = 256  # sub-envs of the rollout that takes the snapshots
SEED_STRIDE = 1_000_003  # pool seed = run seed x stride + stage: distinct per run and stage


class ChaseStartError(ValueError):
    """The prior's rollouts gave too few snapshots (the team never sees the evader)."""


@torch.no_grad()
def snapshot_pool(env, prior_command, size: int, max_steps: int, seed: int,
                  counts: dict | None = None) -> GameState:
    """``size`` game states [size] of ``env`` (a `TransformedEnv` over an ungated `PursuitEnv`,
    as its actor reads it): each the state of one episode on the step its team first saw the
    evader, flown by ``prior_command`` (observation -> action). Episodes that end or pass
    ``max_steps`` without a sighting are dropped and respawned; ``counts`` (optional) receives how
    many episodes reached a sighting, ended before one, or ran out of steps without one."""
    base = env.base_env
    env.set_seed(seed)
    td = env.reset()
    taken: list[GameState] = []
    count, steps = 0, torch.zeros(base.num_envs, dtype=torch.long, device=base.device)
    budget = max_steps * max(4, -(-size // base.num_envs) * 4)  # a bound on the rollout's length
    for _ in range(budget):
        td.set(ACTION, prior_command(td.get(OBS)))
        td = env.step(td)
        state = base.state
        steps += 1
        seen = state.ever_seen.any(-1)
        done = td.get(("next", "done")).reshape(-1)
        take = seen & ~done
        if bool(take.any()):
            taken.append(state[take.nonzero().squeeze(-1)].clone())
            count += int(take.sum())
            if count >= size:
                break
        restart = seen | done | (steps >= max_steps)
        if counts is not None:
            counts["sighted"] = counts.get("sighted", 0) + int(take.sum())
            counts["ended_unseen"] = counts.get("ended_unseen", 0) + int((done & ~seen).sum())
            ran_out = ~done & ~seen & (steps >= max_steps)
            counts["never_seen"] = counts.get("never_seen", 0) + int(ran_out.sum())
        td = td.get("next").clone()
        if bool(restart.any()):
            td.set("_reset", restart.reshape(*td.batch_size, 1))
            td = env.reset(td)
            steps.masked_fill_(restart, 0)
    if count < size:
        raise ChaseStartError(f"chase starts: the prior's rollouts gave {count} of {size} snapshots in "
                              f"{budget} steps (the team rarely sees the evader); lower "
                              f"train.chase_starts.pool_size or set train.chase_starts.fraction=0")
    pool = torch.cat(taken)[:size]
    pool.episode_return = torch.zeros_like(pool.episode_return)
    pool.crashed_ever = torch.zeros_like(pool.crashed_ever)
    pool.chase = torch.ones_like(pool.chase)
    return pool


@torch.no_grad()
def build_pool(cfg, stage: int, device, counts: dict | None = None) -> GameState:
    """The chase-start pool of ``cfg.train.chase_starts`` at ``stage``: the actor's prior on an
    ungated copy of the training env (``make_env(..., training=False)``: the same map,
    observation and evader, its geodesic share included)."""
    chase = cfg.train.chase_starts
    # The global generators are left as they were (building an env draws its seed from torch's):
    # a run builds its pool after a resume restored them, so the pool must not move them.
    with torch.random.fork_rng(devices=[torch.device(device)] if torch.device(device).type == "cuda" else []):
        env = make_env(cfg, POOL_ENVS, device, training=False)
        env.base_env.set_evader_mix(cfg.train.evader_geodesic_fraction)
        set_stage(env, stage)
        prior = make_prior(cfg.env, cfg.model, observation_blocks(cfg)).to(device)
        try:
            return snapshot_pool(env, prior.command, int(chase.pool_size), int(cfg.env.max_steps),
                                 seed=int(cfg.seed) * SEED_STRIDE + stage, counts=counts)
        finally:
            env.close()


def set_chase_starts(env, cfg, stage: int, device) -> None:
    """Give the training ``env`` the chase starts of ``cfg`` at ``stage`` (a fresh pool); nothing
    when ``train.chase_starts.fraction`` is 0."""
    fraction = float(cfg.train.chase_starts.fraction)
    if fraction > 0:
        # A minute or more at Stage 5: said, so that a run without a terminal is not silent.
        print(f"pursuit-train: chase starts: taking {cfg.train.chase_starts.pool_size} snapshots of the "
              f"prior at stage {stage}", file=sys.stderr)
        start = time.perf_counter()
        pool = build_pool(cfg, stage, device)
        print(f"pursuit-train: chase starts: pool ready in {time.perf_counter() - start:.0f} s "
              f"(median snapshot step {int(pool.step.float().median())})", file=sys.stderr)
        env.base_env.set_chase_starts(pool, fraction, cfg.train.chase_starts.get("max_steps"))
