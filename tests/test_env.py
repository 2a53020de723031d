"""PursuitEnv as a TorchRL environment: specs, config, Collector rollouts, resets, seeding, outcomes."""

import functools

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs.utils import check_env_specs

from pursuit.env import STAGES, EnvConfig, EnvConfigError, PursuitEnv
from pursuit.env.state import state_bytes_per_env
from pursuit.world.maps import load_map
from pursuit.world.planner import Planner
from pursuit.world.sensing import Sensing


@functools.cache
def _shared(name="tiny"):
    m = load_map(name)
    return m, Planner(m), Sensing(m)


def make_env(num_envs=4, **overrides):
    name = overrides.get("map", "tiny")
    m, planner, sensing = _shared(name)
    return PursuitEnv(
        {"map": name, **overrides}, num_envs=num_envs, voxel_map=m, planner=planner, sensing=sensing
    )


def _random_actions(gen, num_envs, n=4):
    return torch.rand(num_envs, n, 4, generator=gen) * 2 - 1


@pytest.mark.parametrize("num_envs", [1, 8])
def test_check_env_specs_tiny(num_envs):
    env = make_env(num_envs)
    check_env_specs(env, seed=0)
    assert env.batch_size == torch.Size([num_envs])
    assert env.full_done_spec["done"].shape == (num_envs, 1)
    assert env.full_action_spec["agents", "action"].shape == (num_envs, 4, 4)


@pytest.mark.slow
@pytest.mark.parametrize("num_envs", [1, 8])
def test_check_env_specs_full_map_defaults(num_envs):
    m, planner, sensing = _shared("stage5")
    env = PursuitEnv(None, num_envs=num_envs, voxel_map=m, planner=planner, sensing=sensing)
    assert env.config == EnvConfig() and env.voxel_map.shape == (52, 52, 18)
    check_env_specs(env, seed=0)
    # SPEC §10: at most 16 KiB of state per sub-environment on the Stage-5 map.
    assert state_bytes_per_env(env.state) <= 16 * 1024


def test_config_forms_and_one_line_errors():
    m, planner, sensing = _shared("tiny")
    kw = dict(voxel_map=m, planner=planner, sensing=sensing)
    env = PursuitEnv(OmegaConf.create({"map": "tiny", "stage": 2}), **kw)
    assert env.config.stage == 2 and env.game.evader_speed == STAGES[2][0]
    env = PursuitEnv(EnvConfig(map="tiny", evader_speed=7.5), **kw)
    assert env.game.evader_speed == 7.5
    with pytest.raises(EnvConfigError, match="evadr_speed") as err:
        PursuitEnv({"map": "tiny", "evadr_speed": 3.0}, **kw)
    assert "\n" not in str(err.value)
    with pytest.raises(EnvConfigError, match="evader_policy"):
        PursuitEnv({"map": "tiny", "evader_policy": "teleport"}, **kw)
    with pytest.raises(EnvConfigError, match="reward"):
        PursuitEnv({"map": "tiny", "reward": {"lambda_cpa": 1.0}}, **kw)


def test_collector_random_policy_with_partial_resets():
    num_envs = 8
    env = make_env(num_envs)
    env.set_seed(1)
    collector = Collector(env, None, frames_per_batch=num_envs * 100, total_frames=num_envs * 300)
    batches = list(collector)
    collector.shutdown()
    data = torch.cat(batches, dim=-1)  # [E, T]
    done = data["next", "done"].squeeze(-1)
    partial = done.any(0) & ~done.all(0)
    assert partial.any(), "random play on the tiny map should end some episodes but not all at once"
    # Right after an env's episode ends, that env (only) starts a new one: its step counter is 1.
    steps = data["next", "info", "episode_steps"].squeeze(-1)
    e, t = torch.nonzero(done[:, :-1], as_tuple=True)
    assert (steps[e, t + 1] == 1).all()
    others = ~done[:, :-1]
    assert (steps[:, 1:][others] == steps[:, :-1][others] + 1).all()
    # Every ended episode has exactly one outcome; an open one has none.
    info = data["next", "info"]
    outcome = torch.stack([info[k].squeeze(-1) for k in ("success", "collision", "timeout")]).sum(0)
    assert (outcome == done.long()).all()
    assert (data["next", "agents", "reward"].isfinite()).all()


def test_partial_reset_keeps_other_envs_bit_for_bit():
    env = make_env(6)
    env.set_seed(3)
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        td["agents", "action"] = _random_actions(gen, 6) * 0.3
        td = env.step_mdp(env.step(td))
    before = env.state.clone()
    mask = torch.tensor([True, False, False, True, False, False])
    out = env.reset(td.set("_reset", mask.unsqueeze(-1)))
    after = env.state
    for name, value in before.to_dict().items():
        assert torch.equal(value[~mask], getattr(after, name)[~mask]), name
    assert (after.step[mask] == 0).all() and (after.step[~mask] == 5).all()
    assert torch.equal(out["agents", "observation"][~mask], td["agents", "observation"][~mask])


def test_set_seed_reproduces_rollouts_bit_for_bit():
    def rollout(seed):
        env = make_env(4)
        env.set_seed(seed)
        gen = torch.Generator().manual_seed(7)
        td = env.reset()
        out = []
        for _ in range(25):
            td["agents", "action"] = _random_actions(gen, 4)
            step, td = env.step_and_maybe_reset(td)
            out.append(step)
        return torch.stack(out)

    a, b, c = rollout(5), rollout(5), rollout(6)
    assert (a == b).all()
    assert not torch.equal(a["next", "state"], c["next", "state"])


def test_set_stage_changes_speed_radius_and_tau():
    env = make_env(2)
    for stage, (speed, radius, tau) in STAGES.items():
        env.set_stage(stage)
        assert (env.game.evader_speed, env.game.capture_radius, env.gate_tau) == (speed, radius, tau)
    with pytest.raises(EnvConfigError):
        env.set_stage(9)


def test_timeout_is_truncation_not_termination():
    env = make_env(4, max_steps=5, evader_speed=0.0)
    env.set_seed(0)
    td = env.reset()
    for _ in range(5):
        td["agents", "action"] = torch.zeros(4, 4, 4)
        out = env.step(td)
        td = env.step_mdp(out)
    nxt = out["next"]
    open_ = ~nxt["terminated"]
    assert nxt["truncated"][open_].all() and nxt["done"].all()
    assert (nxt["info", "timeout"] == open_).all()
    assert not (nxt["info", "timeout"] & nxt["terminated"]).any()


def _put_pursuer_in_wall(env, e=0, i=0):
    occ = env.voxel_map.occupancy.nonzero()
    centre = (occ[0].float() + 0.5) * env.voxel_map.voxel_size
    pos = env.state.pos.clone()
    pos[e, i] = centre
    env.state.pos = pos


@pytest.mark.parametrize("crash_terminates", [True, False])
def test_crash_outcome_and_frozen_wreck(crash_terminates):
    env = make_env(2, crash_terminates=crash_terminates, evader_speed=0.0)
    env.set_seed(0)
    td = env.reset()
    _put_pursuer_in_wall(env)
    td["agents", "action"] = torch.zeros(2, 4, 4)
    nxt = env.step(td)["next"]
    info = nxt["agents", "info"]
    assert info["crash"][0, 0] and info["obstacle_hit"][0, 0] and not info["crash"][1].any()
    assert nxt["agents", "info", "r_col"][0, 0] == -env.config.reward.lambda_col
    assert not info["alive"][0, 0]
    assert nxt["terminated"][0] == crash_terminates and not nxt["terminated"][1]
    assert nxt["info", "collision"][0] == crash_terminates
    if not crash_terminates:
        wreck = env.state.pos[0, 0].clone()
        td = env.step_mdp(env.step(td))
        td["agents", "action"] = torch.ones(2, 4, 4)
        nxt = env.step(td)["next"]
        assert torch.equal(env.state.pos[0, 0], wreck)  # frozen, not alive
        assert nxt["agents", "reward"][0, 0] == 0 and not nxt["agents", "info", "alive"][0, 0]


@pytest.mark.parametrize("policy", ["repulsive", "geodesic", "random"])
def test_evader_policies_stay_in_free_space(policy):
    env = make_env(4, evader_policy=policy)
    env.set_seed(2)
    gen = torch.Generator().manual_seed(2)
    td = env.reset()
    start = env.state.evader_pos.clone()
    moved = torch.zeros(4)
    for _ in range(30):
        td["agents", "action"] = _random_actions(gen, 4) * 0.2
        _, td = env.step_and_maybe_reset(td)
        assert not env.voxel_map.is_occupied(env.state.evader_pos).any()
        moved = torch.maximum(moved, (env.state.evader_pos - start).norm(dim=-1))
    assert (moved > 1.0).any(), f"the {policy} evader should move"


def test_render_state_and_explored_ratio():
    env = make_env(3)
    env.set_seed(0)
    td = env.reset()
    ratios = [env.explored_ratio()]
    for _ in range(10):
        td["agents", "action"] = torch.ones(3, 4, 4) * 0.5
        out = env.step(td)
        td = env.step_mdp(out)
        if out["next", "done"].any():
            break
        ratios.append(env.explored_ratio())
        assert torch.equal(ratios[-1], out["next", "info", "explored_ratio"].squeeze(-1))
    r = torch.stack(ratios)
    assert ((r >= 0) & (r <= 1)).all() and (r[1:] >= r[:-1]).all()
    view = env.render_state()
    assert view["pursuer_pos"].shape == (3, 4, 3) and view["evader_pos"].shape == (3, 3)
    assert all(v.device.type == "cpu" for v in view.values())
    assert {"pursuer_yaw", "alive", "goal", "visible", "capture", "crash", "shield"} <= set(view)


def test_reward_terms_sum_to_reward_and_team_reward():
    env = make_env(4)
    env.set_seed(4)
    gen = torch.Generator().manual_seed(4)
    td = env.reset()
    for _ in range(10):
        td["agents", "action"] = _random_actions(gen, 4)
        step, td = env.step_and_maybe_reset(td)
        info = step["next", "agents", "info"]
        total = sum(info[f"r_{k}"] for k in ("dir", "cap", "qual", "col", "imp", "lazy"))
        assert torch.allclose(total, step["next", "agents", "reward"], atol=1e-6)


def test_reset_without_mask_and_with_tensordict_only_reset_key():
    env = make_env(3)
    env.reset()
    out = env.reset(TensorDict({"_reset": torch.tensor([[True], [False], [False]])}, batch_size=[3]))
    assert out["agents", "observation"].shape == (3, 4, 83) and not out["done"].any()


def test_docs_hold_the_generated_tables():
    from pathlib import Path

    from pursuit.env.layout import markdown_table
    from pursuit.env.reward import weights_table

    doc = (Path(__file__).resolve().parent.parent / "docs" / "environment.md").read_text()
    assert markdown_table() in doc, (
        "docs/environment.md: regenerate the layout table from layout.markdown_table()"
    )
    assert weights_table() in doc, (
        "docs/environment.md: regenerate the weights table from reward.weights_table()"
    )


def test_team_spawns_with_one_heading_and_matched_goals():
    """At reset the four pursuers stand on a 24 m square (env.team_spawn_spacing) at the centres of
    clear voxels, share a yaw (uniform per sub-env), the evader is at least 2 x capture radius from
    every pursuer, and the frontier goals are matched to the pursuers by least total distance: no
    other assignment of the same goals is shorter."""
    import itertools

    env = make_env(64)
    env.set_seed(5)
    env.reset()
    s = env.state
    tables = env.game.tables
    gaps = torch.cdist(s.pos, s.pos)
    assert torch.allclose(gaps[:, 0, 1], torch.full((64,), 24.0))
    assert (gaps + 100 * torch.eye(4) >= 24.0 - 1e-4).all()
    voxel = (s.pos / tables.voxel_size).floor().long()
    clear = {tuple(v) for v in tables.spawn_voxels.tolist()}
    assert all(tuple(v) in clear for v in voxel.reshape(-1, 3).tolist())
    assert torch.allclose(s.pos, (voxel.float() + 0.5) * tables.voxel_size)
    assert (s.dist >= 2 * env.game.capture_radius - 1e-4).all()
    assert torch.equal(s.yaw, s.yaw[:, :1].expand_as(s.yaw))
    assert s.yaw[:, 0].std() > 1.0  # headings differ between sub-envs (uniform on [-pi, pi])
    goals = env.game.tables.goal_points[s.goal_cell]  # [E, N, 3]
    dist = torch.cdist(s.pos, goals)  # [E, pursuer, goal]
    own = dist.diagonal(dim1=-2, dim2=-1).sum(-1)
    best = torch.stack([dist[:, range(4), list(p)].sum(-1) for p in itertools.permutations(range(4))]).amin(0)
    assert torch.allclose(own, best, atol=1e-4)


def test_capped_evader_spawn_stays_within_the_cap():
    """env.evader_spawn_max_distance draws the evader within that distance of the nearest pursuer,
    at a clear voxel's centre and at least 2 x capture radius away; without it, map-wide."""
    cap = 60.0
    env = make_env(256, map="stage5", stage=1, evader_spawn_max_distance=cap)
    env.set_seed(3)
    env.reset()
    s = env.state
    nearest = s.dist.amin(-1)
    assert (nearest >= 2 * env.game.capture_radius - 1e-4).all()
    assert (nearest <= cap + 1e-4).float().mean() >= 0.99  # the rest keep a map-wide draw
    tables = env.game.tables
    voxel = (s.evader_pos / tables.voxel_size).floor().long()
    clear = {tuple(v) for v in tables.spawn_voxels.tolist()}
    assert all(tuple(v) in clear for v in voxel.tolist())
    assert torch.allclose(s.evader_pos, (voxel.float() + 0.5) * tables.voxel_size)

    anywhere = make_env(256, map="stage5", stage=1)
    anywhere.set_seed(3)
    anywhere.reset()
    assert (anywhere.state.dist.amin(-1) > cap).float().mean() > 0.5  # map-wide: median ~145 m
    with pytest.raises(EnvConfigError, match="evader_spawn_max_distance"):
        make_env(2, evader_spawn_max_distance=-5.0)


@pytest.mark.parametrize("mode", ["inside", "entry"])
def test_shield_event_inside_every_step_or_entry_only(mode):
    """With the earlier collision rule (`collision: voxel`, the shield a penalty only), a pursuer
    held 2 m from a wall, taken clear, and brought back: with `inside` every step near the wall is
    a shield event (and a lambda_col penalty); with `entry` only the first of each stay."""
    env = make_env(1, shield_event=mode, evader_speed=0.0, collision="voxel")
    env.set_seed(0)
    td = env.reset()
    occ = env.voxel_map.occupancy
    assert occ[1, 10, 2] and not occ[1, 9, 2]  # a wall face at y = 60 m, free space in front of it
    near = torch.tensor([9.0, 58.0, 15.0])
    clear = env.state.pos[0, 0].clone()
    events, penalties = [], []
    for where in (near, near, near, clear, near, near):
        pos = env.state.pos.clone()
        pos[0, 0] = where
        env.state.pos = pos
        td["agents", "action"] = torch.zeros(1, 4, 4)
        out = env.step(td)
        nxt = out["next"]
        assert not nxt["done"].any()
        events.append(bool(nxt["agents", "info", "shield"][0, 0]))
        penalties.append(float(nxt["agents", "info", "r_col"][0, 0]))
        td = env.step_mdp(out)
    inside, entry = [True, True, True, False, True, True], [True, False, False, False, True, False]
    expected = inside if mode == "inside" else entry
    assert events == expected
    assert penalties == [-env.config.reward.lambda_col * e for e in expected]


def test_explore_bonus_pays_each_pursuer_its_own_coverage():
    """Only pursuer 0 moves: every growth of the team's explored ratio is its own, so it earns
    lambda_explore times that growth and the hovering teammates earn nothing."""
    m, planner, sensing = _shared("tiny")
    env = PursuitEnv({"map": "tiny", "visibility_range": 12.0, "explore_period": 1, "evader_speed": 0.0,
                      "reward": {"lambda_explore": 2.0}}, num_envs=1, voxel_map=m, planner=planner,
                     sensing=sensing)
    env.set_seed(0)
    td = env.reset()
    grown = 0
    for _ in range(60):
        before = env.state.explored_ratio.clone()
        action = torch.zeros(1, 4, 4)
        action[0, 0, 0] = 1.0  # pursuer 0 flies straight ahead
        td["agents", "action"] = action
        out = env.step(td)
        bonus = out["next", "agents", "info", "r_explore"][0, :, 0]
        growth = float(env.state.explored_ratio[0] - before[0])
        assert bonus[0].item() == pytest.approx(2.0 * growth, abs=1e-6)
        assert torch.equal(bonus[1:], torch.zeros(3))
        grown += growth > 0
        td = env.step_mdp(out)
    assert grown >= 2
    off = make_env(1, evader_speed=0.0)  # lambda_explore = 0: SPEC's reward, no such term
    off.set_seed(0)
    td = off.reset()
    td["agents", "action"] = torch.ones(1, 4, 4)
    assert not off.step(td)["next", "agents", "info", "r_explore"].any()


def test_a_cpu_env_with_several_threads_warns_once(monkeypatch):
    import warnings

    import pursuit.env.pursuit_env as module

    monkeypatch.setattr(module, "_THREADS_WARNED", False)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            make_env(1)  # one thread: silent
        torch.set_num_threads(2)
        with pytest.warns(RuntimeWarning, match="torch.set_num_threads"):
            make_env(1)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            make_env(1)  # once per process
    finally:
        torch.set_num_threads(threads)


def test_an_env_that_reads_fewer_blocks_computes_the_same_episodes():
    """observed_blocks (a 50-D profile) and critic_state=False: the same episodes as the full env,
    step for step (same rewards, outcomes and the profile's channels); the team-coupled blocks no
    reader reads and the unread critic state are zeros; a read critic state keeps every block."""
    from pursuit.env.layout import BLOCKS, PROFILES, indices

    m, planner, sensing = _shared("tiny")
    shared = {"voxel_map": m, "planner": planner, "sensing": sensing}
    full = PursuitEnv({"map": "tiny"}, num_envs=8, **shared)
    lite = PursuitEnv({"map": "tiny"}, num_envs=8, observed_blocks=PROFILES["lite"], critic_state=False,
                      **shared)
    central = PursuitEnv({"map": "tiny"}, num_envs=8, observed_blocks=PROFILES["lite"], **shared)
    check_env_specs(lite, seed=0)
    rollouts = []
    for env in (full, lite, central):
        env.set_seed(3)
        gen = torch.Generator().manual_seed(7)
        td, steps = env.reset(), []
        for _ in range(40):
            td["agents", "action"] = _random_actions(gen, 8)
            step, td = env.step_and_maybe_reset(td)
            steps.append(step)
        rollouts.append(torch.stack(steps))
    a, b, c = rollouts
    keep = indices(PROFILES["lite"])
    obs = ("next", "agents", "observation")
    assert torch.equal(a[obs][..., keep], b[obs][..., keep])
    for key in (("next", "agents", "reward"), ("next", "done"), ("next", "info", "success")):
        assert torch.equal(a[key], b[key]), key
    for name in ("teammates", "slot", "encirclement"):
        assert (b[obs][..., BLOCKS[name].slice] == 0).all() and (a[obs][..., BLOCKS[name].slice] != 0).any()
    assert (b["next", "state"] == 0).all()
    assert torch.equal(a[obs], c[obs]) and torch.equal(a["next", "state"], c["next", "state"])
    with pytest.raises(ValueError, match="unknown block"):
        PursuitEnv({"map": "tiny"}, observed_blocks=["lidar", "wings"], **shared)


def test_the_training_env_reads_what_the_baseline_reads():
    from hydra import compose, initialize_config_dir

    from pursuit.config import CONF_DIR
    from pursuit.training.builders import make_env as make_training_env

    for baseline, skipped, state in (("ours_lite", {"teammates", "slot", "encirclement"}, False),
                                     ("full_obs", set(), False), ("ctde_mappo", set(), True)):
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            cfg = compose("config", overrides=["+experiment=tiny", f"baseline={baseline}"])
        game = make_training_env(cfg, 2).base_env.game
        assert (set(game.unobserved), game.critic_state) == (skipped, state), baseline
