"""Chase starts (train.chase_starts, pursuit.training.chase_starts): training episodes that begin
from snapshots of the prior's own rollouts at the team's first sighting. A snapshot is a state a
rollout reached, with the memory it had; the training env starts from it with its gate open; a
fraction of 0 changes nothing; evaluation never uses it."""

from __future__ import annotations

import torch
from test_train import make_cfg

from pursuit.baselines.priors import make_prior
from pursuit.config import observation_blocks
from pursuit.env.game import NEVER_SEEN
from pursuit.env.keys import ACTION, OBS
from pursuit.training.builders import make_env, set_stage
from pursuit.training.chase_starts import build_pool, snapshot_pool

CHASE = ("train.chase_starts.fraction=1.0", "train.chase_starts.pool_size=16",
         "model.guidance_prior=true")


def _cfg(*extra):
    return make_cfg(*CHASE, *extra)


def test_a_snapshot_is_the_state_a_rollout_of_the_prior_reached():
    """Replayed: the same seed and the prior's commands reach, on the first step any team sees the
    evader, exactly the pool's first snapshot (every field, the memory channels and the explored
    mask included, the step count kept), with its return zeroed and its chase flag set."""
    cfg = _cfg()
    pool = build_pool(cfg, 1, "cpu")
    assert pool.batch_size[0] == 16 and bool(pool.chase.all())
    env = make_env(cfg, 256, "cpu", training=False)
    set_stage(env, 1)
    prior = make_prior(cfg.env, cfg.model, observation_blocks(cfg))
    env.set_seed(int(cfg.seed) * 1_000_003 + 1)
    td = env.reset()
    for _ in range(int(cfg.env.max_steps)):
        td.set(ACTION, prior.command(td.get(OBS)))
        td = env.step(td)
        state = env.base_env.state
        seen = state.ever_seen.any(-1) & ~td.get(("next", "done")).reshape(-1)
        if bool(seen.any()):
            break
        td = td.get("next")
    first = state[seen.nonzero()[0, 0]]
    snap = pool[0]
    for name, value in first.to_dict().items():
        if name in ("episode_return", "crashed_ever", "chase"):
            continue
        assert torch.equal(getattr(snap, name), value), name
    assert float(snap.episode_return) == 0.0 and bool(snap.chase)


def test_the_snapshots_memory_agrees_with_what_its_pursuers_saw():
    """Every snapshot: a pursuer seeing the evader remembers it where it is (since_seen 0); one
    that never saw it has no memory (NEVER_SEEN, zero position); the team has seen it."""
    pool = build_pool(_cfg(), 1, "cpu")
    assert bool(pool.ever_seen.any(-1).all())
    seeing = pool.visible
    assert bool((pool.since_seen[seeing] == 0).all())
    where = pool.evader_pos.unsqueeze(-2).expand_as(pool.seen_pos)
    assert torch.equal(pool.seen_pos[seeing], where[seeing])
    never = ~pool.ever_seen
    assert bool((pool.since_seen[never] == NEVER_SEEN).all())
    assert bool((pool.seen_pos[never] == 0).all())


def test_the_training_env_starts_from_the_pool_with_the_gate_open():
    """fraction 1: every sub-env's reset state is a pool row, flagged as a chase start; the gate,
    closed on a fresh spawn at Stage 1 of the tiny map, shows those episodes' target channels."""
    cfg = _cfg()
    pool = build_pool(cfg, 1, "cpu")
    env = make_env(cfg, 8, "cpu", training=True)
    env.base_env.set_chase_starts(pool, 1.0)
    env.set_seed(0)
    td = env.reset()
    state = env.base_env.state
    rows = torch.stack([pool.pos.flatten(1) == p.flatten() for p in state.pos.flatten(1)]).all(-1)
    assert bool(rows.any(-1).all())
    assert bool(td.get(("info", "chase_start")).all())
    assert env.base_env.game.gate_closed(state) is not None
    assert not bool(env.base_env.game.gate_closed(state).any())
    raw, _ = env.base_env.game.observe(state)
    kept = observation_blocks(cfg)
    from pursuit.env.layout import indices

    torch.testing.assert_close(td.get(OBS), raw[..., indices(kept)])
    assert td.get(OBS).abs().sum() > 0


def test_a_fraction_of_zero_changes_nothing():
    """With a pool set at fraction 0, and with none, the same seed spawns the same episodes, bit for
    bit, over resets and steps: the option draws nothing from the env's stream when off."""
    cfg = _cfg("train.chase_starts.fraction=0.0")
    pool = build_pool(_cfg(), 1, "cpu")
    outs = []
    for with_pool in (False, True):
        env = make_env(cfg, 8, "cpu", training=True)
        if with_pool:
            env.base_env.set_chase_starts(pool, 0.0)
        env.set_seed(5)
        hold = lambda td: td.set(ACTION, torch.zeros(8, 4, 4))  # noqa: E731 (no random actions)
        outs.append(env.rollout(40, hold, break_when_any_done=False))
    assert torch.equal(outs[0].get(OBS), outs[1].get(OBS))


def test_evaluation_never_uses_chase_starts():
    """An evaluation env (make_env(training=False), what pursuit-eval builds) of a config asking for
    chase starts spawns plainly."""
    cfg = _cfg()
    env = make_env(cfg, 8, "cpu", training=False)
    assert env.base_env.chase_pool is None
    td = env.reset()
    assert not bool(td.get(("info", "chase_start")).any())


def test_a_rollout_without_sightings_is_one_clear_error(monkeypatch):
    """Where the team never sees the evader (line of sight patched off) the pool cannot fill: one
    line naming the settings to change, after a bounded rollout."""
    import pytest

    from pursuit.training.chase_starts import ChaseStartError

    cfg = _cfg()
    env = make_env(cfg, 4, "cpu", training=False)
    sensing = env.base_env.game.sensing
    monkeypatch.setattr(sensing, "line_of_sight", lambda a, b: torch.zeros(a.shape[:-1], dtype=torch.bool))
    with pytest.raises(ChaseStartError, match="train.chase_starts.pool_size"):
        snapshot_pool(env, lambda obs: torch.zeros(*obs.shape[:-1], 4), 10, 5, seed=0)


def test_a_chase_limit_cuts_chase_starts_alone():
    """train.chase_starts.max_steps=3: a chase start is truncated 3 steps after its snapshot (its
    step count + 3), not terminated; a plain spawn keeps env.max_steps."""
    cfg = _cfg("train.chase_starts.max_steps=3")
    pool = build_pool(cfg, 1, "cpu")
    env = make_env(cfg, 8, "cpu", training=True)
    env.base_env.set_chase_starts(pool, 0.5, 3)
    env.set_seed(2)
    td = env.reset()
    state = env.base_env.state
    chase = state.chase.clone()
    assert bool(chase.any()) and bool((~chase).any())
    assert torch.equal(state.step_limit[chase], (state.step[chase] + 3).clamp(max=int(cfg.env.max_steps)))
    assert bool((state.step_limit[~chase] == int(cfg.env.max_steps)).all())
    hold = torch.zeros(8, 4, 4)
    ended_at = torch.full((8,), -1)
    for t in range(3):
        td.set(ACTION, hold)
        td = env.step(td)
        done = td.get(("next", "done")).reshape(-1)
        truncated = td.get(("next", "truncated")).reshape(-1)
        ended_at = torch.where(done & (ended_at < 0), t, ended_at)
        if t == 2:
            cut = chase & (ended_at == 2)
            assert bool(truncated[cut].all())
        td = td.get("next")
    # Every chase start has ended by its third step (captured, crashed or cut); plain ones rarely.
    assert bool((ended_at[chase] >= 0).all())


def test_a_mix_over_the_geodesic_evader_is_refused():
    """train.evader_geodesic_fraction mixes the geodesic evader into env.evader_policy's: over the
    geodesic one it would change nothing, so it is one line, not a silent no-op; over the
    repulsive one it validates."""
    import pytest

    from pursuit.config import checks
    from pursuit.config.checks import ConfigError

    with pytest.raises(ConfigError, match="env.evader_policy=repulsive"):
        checks.validate(make_cfg("env.evader_policy=geodesic", "train.evader_geodesic_fraction=0.5"))
    checks.validate(make_cfg("env.evader_policy=repulsive", "train.evader_geodesic_fraction=0.5"))
