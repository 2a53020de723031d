"""The 83-D observation: each block holds what the layout table says; zero communication (SPEC §3-§4).

References are computed here from the game state with an explicit rotation matrix and the
planner / sensing modules, not with the env's own observation code.
"""

import functools
import math

import pytest
import torch

from pursuit.env import PursuitEnv
from pursuit.env.layout import BLOCKS, PROFILES, indices
from pursuit.world.maps import load_map
from pursuit.world.planner import Planner
from pursuit.world.sensing import Sensing

N = 4


@functools.cache
def _shared():
    m = load_map("tiny")
    return m, Planner(m), Sensing(m)


def make_env(num_envs=4, **overrides):
    m, planner, sensing = _shared()
    return PursuitEnv(
        {"map": "tiny", **overrides}, num_envs=num_envs, voxel_map=m, planner=planner, sensing=sensing
    )


def to_body(v, yaw):
    """R_z(-yaw) v with an explicit rotation matrix (independent of the env's helper)."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    rot_t = torch.stack(
        (torch.stack((c, s, z), -1), torch.stack((-s, c, z), -1), torch.stack((z, z, o), -1)), -2
    )
    return (rot_t @ v.unsqueeze(-1)).squeeze(-1)


def block(obs, name):
    return obs[..., BLOCKS[name].slice]


def _played(env, steps=8, seed=0, scale=0.4):
    env.set_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    out = None
    for _ in range(steps):
        td["agents", "action"] = (torch.rand(env.num_envs, N, 4, generator=gen) * 2 - 1) * scale
        out = env.step(td)
        td = env.step_mdp(out)
    return out["next"]


def _expected_goal(env, s):
    tracking = (s.ever_seen & (s.since_seen < env.config.memory_horizon)).unsqueeze(-1)
    return torch.where(tracking, s.seen_pos, env.game.tables.goal_points[s.goal_cell])


def test_blocks_hold_what_they_claim():
    env = make_env(6)
    nxt = _played(env)
    obs, s = nxt["agents", "observation"], env.state
    m, planner, sensing = _shared()
    atol = 1e-5
    # The LiDAR reads the obstacles and the live teammates (SPEC §3), the nearer in each sector.
    lidar = torch.minimum(sensing.lidar(s.pos, s.yaw), sensing.body_ranges(s.pos, s.yaw, s.alive))
    assert torch.allclose(block(obs, "lidar"), lidar, atol=atol)
    cfg = env.config
    leg = planner.direction(s.pos, _expected_goal(env, s), gain=cfg.centring_gain, length=cfg.centring_length)
    guidance = to_body(leg, s.yaw)
    assert torch.allclose(block(obs, "guidance"), guidance, atol=atol)
    assert torch.equal(block(obs, "agent_id"), torch.eye(N).expand(6, N, N))
    imu = torch.stack((torch.sin(s.yaw), torch.cos(s.yaw), s.yaw_rate / 0.8), -1)
    assert torch.allclose(block(obs, "imu"), imu, atol=atol)
    commanded_frame = s.yaw - 0.1 * s.yaw_rate
    self_v = to_body(s.vel, commanded_frame) / torch.tensor([8.0, 4.0, 3.0])
    assert torch.allclose(block(obs, "self_v"), self_v, atol=atol)
    seen = s.ever_seen.unsqueeze(-1)
    dp = torch.where(seen, to_body(s.seen_pos - s.pos, s.yaw) / 60.0, 0.0)
    assert torch.allclose(block(obs, "target_dp"), dp, atol=atol)
    tracking = s.ever_seen & (s.since_seen < 100)
    assert torch.equal(block(obs, "mode").squeeze(-1), tracking.float())
    assert torch.allclose(block(obs, "delay").squeeze(-1), (s.since_seen.float() / 100).clamp(max=1.0))
    # Nearest teammate first: its distance slot holds the smallest distance to an alive teammate.
    gaps = torch.cdist(s.pos, s.pos) + torch.eye(N) * 1e9 + (~s.alive).unsqueeze(-2) * 1e6
    mates = block(obs, "teammates").reshape(6, N, 3, 8)
    nearest = gaps.amin(-1)
    ok = nearest < 1e5
    assert torch.allclose(mates[..., 0, 6][ok], nearest[ok] / 60.0, atol=atol)
    slot = block(obs, "slot")[..., :4]
    assert ((slot.sum(-1) == 1) | (slot.sum(-1) == 0)).all()
    # The critic state: the 4 observations, then the evader's position and velocity.
    state = nxt["state"]
    assert torch.equal(state[:, : 4 * 83], obs.flatten(-2))
    extent = torch.tensor(m.shape, dtype=torch.float32) * m.voxel_size
    assert torch.allclose(state[:, 332:335], env.state.evader_pos / extent * 2 - 1, atol=atol)
    assert torch.allclose(state[:, 335:338], env.state.evader_vel / 10.0, atol=atol)


def test_euclidean_guidance_is_the_straight_line():
    env = make_env(4, guidance="euclidean")
    nxt = _played(env, steps=4)
    s = env.state
    delta = _expected_goal(env, s) - s.pos
    expected = to_body(delta / delta.norm(dim=-1, keepdim=True).clamp(min=1e-9), s.yaw)
    assert torch.allclose(block(nxt["agents", "observation"], "guidance"), expected, atol=1e-5)


def test_tracking_guidance_follows_own_sighting_only():
    env = make_env(2)
    env.set_seed(0)
    env.reset()
    s = env.state.clone()
    s.ever_seen = torch.zeros_like(s.ever_seen)
    s.since_seen = torch.full_like(s.since_seen, 1 << 30)
    s.ever_seen[:, 0] = True
    s.since_seen[:, 0] = 3
    s.seen_pos[:, 0] = s.evader_pos
    obs, _ = env.game.observe(s)
    m, planner, _ = _shared()
    pull = {"gain": env.config.centring_gain, "length": env.config.centring_length}
    expected0 = to_body(planner.direction(s.pos[:, 0], s.evader_pos, **pull), s.yaw[:, 0])
    assert torch.allclose(block(obs, "guidance")[:, 0], expected0, atol=1e-5)
    frontier1 = env.game.tables.goal_points[s.goal_cell[:, 1]]
    expected1 = to_body(planner.direction(s.pos[:, 1], frontier1, **pull), s.yaw[:, 1])
    assert torch.allclose(block(obs, "guidance")[:, 1], expected1, atol=1e-5)
    # Pursuer 1 has no sighting of its own: its target channels stay empty, mode 0, delay 1.
    assert torch.equal(block(obs, "target_dp")[:, 1], torch.zeros(2, 3))
    assert (block(obs, "mode")[:, 1] == 0).all() and (block(obs, "delay")[:, 1] == 1).all()
    assert (block(obs, "mode")[:, 0] == 1).all()


@pytest.mark.parametrize("mate", [1, 3])
def test_zero_communication_under_the_lite_profile(mate):
    env = make_env(4)
    _played(env, steps=6, seed=mate)
    s = env.state.clone()
    obs, _ = env.game.observe(s)
    p = s.clone()
    # Perturb everything a teammate carries, but not the world it shares with the others.
    # Perturb everything a teammate carries but its body (its position and whether it flies), which
    # the others' range sensors see; not the world it shares with the others either.
    gen = torch.Generator().manual_seed(mate)
    for name in ("vel", "acc", "seen_pos", "seen_vel"):
        v = getattr(p, name).clone()
        v[:, mate] = 5.0 * torch.randn(4, 3, generator=gen)
        setattr(p, name, v)
    for name in ("yaw", "yaw_rate"):
        v = getattr(p, name).clone()
        v[:, mate] = torch.rand(4, generator=gen)
        setattr(p, name, v)
    p.since_seen[:, mate] = 0
    p.ever_seen[:, mate] = True
    perturbed, _ = env.game.observe(p)
    lite = indices(PROFILES["lite"])
    others = [i for i in range(N) if i != mate]
    assert torch.equal(perturbed[:, others][..., lite], obs[:, others][..., lite])
    # The team-coupled block is where the teammate shows up, so the test can tell.
    assert not torch.equal(block(perturbed[:, others], "teammates"), block(obs[:, others], "teammates"))


def test_a_lite_observation_sees_a_teammate_that_comes_near():
    """The 50-D profile has no teammate block, yet a teammate flown close into open space shows on
    the observer's LiDAR (the ray toward it reads its distance), and nowhere else; with
    env.lidar_sees_pursuers=false it does not show at all."""
    lite = indices(PROFILES["lite"])
    lidar = BLOCKS["lidar"].slice
    for sees in (True, False):
        env = make_env(1, lidar_sees_pursuers=sees)
        env.set_seed(0)
        env.reset()
        s = env.state.clone()
        m, _, sensing = _shared()
        free = (~m.occupancy).nonzero()
        # A free voxel whose 3x3x3 block is free, so a teammate 2 m away reads nearer than any wall.
        occ = torch.nn.functional.pad(m.occupancy.float()[None, None], (1, 1, 1, 1, 1, 1), value=1.0)
        clear = torch.nn.functional.max_pool3d(occ, 3, stride=1)[0, 0] == 0
        cell = next(v for v in free if clear[tuple(v)])
        centre = (cell.float() + 0.5) * m.voxel_size
        far = s.clone()
        pos = far.pos.clone()
        pos[0, 0] = centre
        pos[0, 1:] = (free[0].float() + 0.5) * m.voxel_size  # the others parked apart
        far.pos, far.alive = pos, torch.tensor([[True, True, False, False]])
        near = far.clone()
        pos = near.pos.clone()
        pos[0, 1] = centre + torch.tensor([2.0, 0.0, 0.0])
        near.pos = pos
        moved = far.clone()
        moved.pos = near.pos
        moved.alive = torch.tensor([[True, False, False, False]])  # parked there but not flying
        obs_far, _ = env.game.observe(far)
        obs_near, _ = env.game.observe(near)
        obs_dead, _ = env.game.observe(moved)
        gone = far.clone()
        gone.alive = moved.alive
        obs_gone, _ = env.game.observe(gone)
        changed = (obs_far[0, 0, lite] != obs_near[0, 0, lite]).nonzero().squeeze(-1)
        if not sees:
            assert changed.numel() == 0
            continue
        assert changed.numel() >= 1 and all(lidar.start <= lite[i] < lidar.stop for i in changed)
        assert float(obs_near[0, 0, lidar].min()) == pytest.approx(2.0 / 30.0, abs=1e-4)
        assert torch.equal(obs_dead[0, 0, lite], obs_gone[0, 0, lite])  # a crashed drone is no body


def test_sightings_are_never_shared():
    env = make_env(6)
    env.set_seed(5)
    gen = torch.Generator().manual_seed(5)
    td = env.reset()
    changed_any = False
    for _ in range(25):
        before = env.state.clone()
        td["agents", "action"] = (torch.rand(6, N, 4, generator=gen) * 2 - 1) * 0.3
        out = env.step(td)
        s = env.state
        changed = (s.seen_pos != before.seen_pos).any(-1) | (s.ever_seen != before.ever_seen)
        assert (~changed | s.visible).all(), "a pursuer's memory changed without its own sighting"
        changed_any |= bool(changed.any())
        td = env.step_mdp(out)
        if out["next", "done"].any():
            td = env.reset(td.set("_reset", out["next", "done"]))
    assert changed_any, "the test should see some sightings on the tiny map"


def test_observation_is_finite_and_about_unit_scale():
    env = make_env(8)
    nxt = _played(env, steps=10, scale=1.0)
    obs = nxt["agents", "observation"]
    assert obs.isfinite().all()
    bounded = [
        i
        for b in BLOCKS.values()
        if b.name not in ("target_dp", "target_dv", "teammates", "slot")
        for i in range(b.start, b.stop)
    ]
    assert obs[..., bounded].abs().max() <= 1.0 + 1e-5
    assert math.isfinite(float(obs.abs().max()))


def test_slot_and_encirclement_blocks_for_a_known_ring():
    env = make_env(1)
    env.set_seed(0)
    env.reset()
    s = env.state.clone()
    centre = torch.tensor([48.0, 48.0, 15.0])
    angles = torch.tensor([0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    ring = centre + 20.0 * torch.stack((torch.cos(angles), torch.sin(angles), torch.zeros(4)), -1)
    s.pos = ring.unsqueeze(0)
    s.yaw = torch.zeros(1, 4)
    s.alive = torch.ones(1, 4, dtype=torch.bool)
    s.ever_seen = torch.tensor([[True, False, False, False]])
    s.seen_pos = centre.expand(1, 4, 3).clone()
    obs, _ = env.game.observe(s)
    # Pursuer 0 sees an even ring: largest gap and own gap are a quarter turn; it is first by
    # bearing (slot 0), and slot 0 sits at bearing 0, capture radius (8 m) from the estimate.
    assert torch.allclose(block(obs, "encirclement")[0, 0], torch.tensor([0.25, 0.25]), atol=1e-5)
    slot = block(obs, "slot")[0, 0]
    assert torch.equal(slot[:4], torch.tensor([1.0, 0.0, 0.0, 0.0]))
    assert torch.allclose(slot[4:], torch.tensor([(8.0 - 20.0) / 60.0, 0.0, 0.0]), atol=1e-5)
    # Pursuers without a sighting of their own get empty blocks.
    assert torch.equal(block(obs, "slot")[0, 1:], torch.zeros(3, 7))
    assert torch.equal(block(obs, "encirclement")[0, 1:], torch.zeros(3, 2))
    # With the pursuer at bearing pi/2 lost, the largest gap is half a turn.
    s.alive = torch.tensor([[True, False, True, True]])
    obs, _ = env.game.observe(s)
    assert torch.allclose(block(obs, "encirclement")[0, 0], torch.tensor([0.5, 0.5]), atol=1e-5)
