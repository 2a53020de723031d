"""Property tests (hypothesis) of the game rules over random actions and seeds (SPEC §2).

Each example plays a few steps on the tiny map and checks, with the world's own occupancy test
(`VoxelMap.is_occupied`) and distances recomputed here: speeds within bounds, no pursuer inside
an obstacle without a crash flag, capture exactly when a pursuer is within R_c, the evader never
inside an obstacle, and partial resets leaving the other sub-environments untouched.
"""

import functools

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from pursuit.env import PursuitEnv
from pursuit.env.dynamics import commanded_velocity
from pursuit.world.maps import load_map
from pursuit.world.planner import Planner
from pursuit.world.sensing import Sensing

E, N, STEPS = 4, 4, 12
BOUNDS = torch.tensor([8.0, 4.0, 3.0])


@functools.cache
def _env(policy: str, crash_terminates: bool):
    m = load_map("tiny")
    planner, sensing = _tables()
    cfg = {"map": "tiny", "evader_policy": policy, "crash_terminates": crash_terminates}
    return PursuitEnv(cfg, num_envs=E, voxel_map=m, planner=planner, sensing=sensing)


@functools.cache
def _tables():
    m = load_map("tiny")
    return Planner(m), Sensing(m)


def to_body(v, yaw):
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack((c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]), -1)


@given(action=st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=4, max_size=4))
def test_commanded_speed_within_bounds(action):
    v, yaw_rate = commanded_velocity(torch.tensor(action), BOUNDS, 0.8)
    assert (v.abs() <= BOUNDS).all() and abs(float(yaw_rate)) <= 0.8 + 1e-6


@given(
    seed=st.integers(0, 2**16),
    scale=st.sampled_from([0.3, 1.0, 2.0]),
    policy=st.sampled_from(["repulsive", "geodesic", "random"]),
    crash_terminates=st.booleans(),
)
def test_game_rules_hold_over_random_play(seed, scale, policy, crash_terminates):
    env = _env(policy, crash_terminates)
    m = env.voxel_map
    radius = env.game.capture_radius
    env.set_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    assert not m.is_occupied(env.state.pos).any() and not m.is_occupied(env.state.evader_pos).any()
    for _ in range(STEPS):
        before = env.state.clone()
        # Actions beyond [-1, 1] too: the env must clip them to the bounds.
        td["agents", "action"] = (torch.rand(E, N, 4, generator=gen) * 2 - 1) * scale
        out = env.step(td)
        nxt, s = out["next"], env.state
        alive0 = before.alive
        # Commanded speeds stay within the bounds (body frame of the yaw the command was given in).
        body = to_body((s.pos - before.pos) / 0.1, before.yaw)
        assert (body.abs() <= BOUNDS + 1e-3).all()
        assert (s.yaw_rate.abs() <= 0.8 + 1e-6).all()
        assert ((s.pos == before.pos).all(-1) | alive0).all(), "a pursuer that is not alive moved"
        # No pursuer inside an obstacle (or outside the world) without a crash flagged.
        crash = nxt["agents", "info", "crash"].squeeze(-1)
        inside = m.is_occupied(s.pos)
        assert (~(inside & alive0) | crash).all()
        assert not (inside & s.alive).any()
        # Capture fires exactly when some pursuer that was alive is within R_c of the evader.
        dist = (s.pos - s.evader_pos.unsqueeze(-2)).norm(dim=-1)
        expected = ((dist <= radius) & alive0).any(-1)
        assert torch.equal(nxt["agents", "info", "capture"][:, 0, 0], expected)
        assert torch.equal(nxt["info", "success"].squeeze(-1), expected)
        # The evader never enters an occupied voxel nor leaves the world.
        assert not m.is_occupied(s.evader_pos).any()
        td = env.step_mdp(out)
        done = nxt["done"]
        if done.any():
            td = env.reset(td.set("_reset", done))


@settings(max_examples=12)
@given(
    seed=st.integers(0, 2**16), mask=st.lists(st.booleans(), min_size=E, max_size=E), steps=st.integers(0, 6)
)
def test_partial_reset_leaves_other_envs_unchanged(seed, mask, steps):
    env = _env("repulsive", False)
    env.set_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    for _ in range(steps):
        td["agents", "action"] = torch.rand(E, N, 4, generator=gen) * 2 - 1
        td = env.step_mdp(env.step(td))
    before = env.state.clone()
    before_obs = td["agents", "observation"].clone()
    reset = torch.tensor(mask)
    # Like a collector, pass the current data along: torchrl keeps it for the sub-envs not reset.
    out = env.reset(td.set("_reset", reset.unsqueeze(-1)))
    keep = ~reset
    for name, value in before.to_dict().items():
        assert torch.equal(getattr(env.state, name)[keep], value[keep]), name
    assert torch.equal(out["agents", "observation"][keep], before_obs[keep])
    assert (env.state.step[reset] == 0).all()
