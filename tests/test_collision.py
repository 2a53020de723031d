"""The paper's collision term (docs/spec.md §2): exact clearance, shield triggers as collisions,
guidance that keeps the clearance, and a training gate that withholds sighting-derived guidance."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from torchrl.envs import TransformedEnv

from pursuit.env import PursuitEnv
from pursuit.env.config import EnvConfig
from pursuit.env.dynamics import pursuer_events
from pursuit.env.layout import OBS_LAYOUT
from pursuit.env.tables import MapTables
from pursuit.transforms import VisibilityGate
from pursuit.world.maps import load_map
from pursuit.world.planner import Planner
from pursuit.world.sensing import Sensing
from pursuit.world.voxel_map import VoxelMap

VOXEL = 6.0


def brute_clearance(occ: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest occupied box or the world boundary, capped at a
    voxel edge (0 outside the world): a loop over every occupied voxel, independent of the table."""
    ext = np.array(occ.shape) * VOXEL
    out = []
    for p in points:
        if not ((p >= 0) & (p < ext)).all():
            out.append(0.0)
            continue
        best = min(VOXEL, float(np.min(np.minimum(p, ext - p))))
        for idx in zip(*np.nonzero(occ)):
            lo = np.array(idx) * VOXEL
            gap = np.maximum(np.maximum(lo - p, p - (lo + VOXEL)), 0.0)
            best = min(best, float(np.linalg.norm(gap)))
        out.append(best)
    return np.array(out)


@given(seed=st.integers(0, 10_000), density=st.floats(0.0, 0.5))
def test_clearance_is_exact_against_every_occupied_box(seed, density):
    gen = torch.Generator().manual_seed(seed)
    occ = torch.rand(5, 4, 3, generator=gen) < density
    occ[0, 0, 0] = False  # some free voxel for the tables' goal points
    tables = MapTables(VoxelMap(occ, voxel_size=VOXEL), visibility_range=30.0, cache_dir=None)
    ext = torch.tensor(occ.shape, dtype=torch.float32) * VOXEL
    points = torch.rand(64, 3, generator=gen) * (ext + 4.0) - 2.0
    expected = brute_clearance(occ.numpy(), points.numpy().astype(np.float64))
    np.testing.assert_allclose(tables.clearance(points).numpy(), expected, atol=1e-4)


def _one_block_tables() -> MapTables:
    occ = torch.zeros(5, 5, 5, dtype=torch.bool)
    occ[2, 2, 2] = True  # one occupied box, [12, 18]^3
    return MapTables(VoxelMap(occ, voxel_size=VOXEL), visibility_range=30.0, cache_dir=None)


@pytest.mark.parametrize("collision", ["shield", "voxel"])
def test_just_inside_the_shield_collides_just_outside_does_not(collision):
    tables, shield = _one_block_tables(), 2.2
    # just inside on the box's -x side, just outside on its +y side, two teammates far from both
    pos = torch.tensor([[[12.0 - (shield - 0.01), 15.0, 15.0], [15.0, 18.0 + shield + 0.01, 15.0],
                         [3.0, 27.0, 15.0], [27.0, 27.0, 15.0]]])
    alive = torch.ones(1, 4, dtype=torch.bool)
    lidar_min = torch.tensor([[shield - 0.01, shield + 0.01, 30.0, 30.0]])
    ev = pursuer_events(tables, pos, torch.zeros_like(pos), alive, lidar_min, team_crash_distance=2.0,
                        shield_distance=shield, collision=collision)
    assert ev["shield"][0].tolist() == [True, False, False, False]
    assert not ev["obstacle_hit"].any() and not ev["team_hit"].any()
    assert ev["crash"][0].tolist() == ([True, False, False, False] if collision == "shield" else [False] * 4)


@functools.cache
def _tiny():
    m = load_map("tiny")
    return m, Planner(m), Sensing(m)


def _env(num_envs=1, training_gate=False, **cfg):
    m, planner, sensing = _tiny()
    return PursuitEnv({"map": "tiny", "evader_speed": 0.0, **cfg}, num_envs=num_envs, voxel_map=m,
                      planner=planner, sensing=sensing, training_gate=training_gate)


def test_a_shield_trigger_ends_the_episode_as_a_shield_collision():
    env = _env()
    env.set_seed(0)
    td = env.reset()
    assert env.voxel_map.occupancy[1, 10, 2] and not env.voxel_map.occupancy[1, 9, 2]  # a face at y = 60 m
    pos = env.state.pos.clone()
    pos[0, 0] = torch.tensor([9.0, 60.0 - 2.1, 15.0])
    env.state.pos = pos
    td["agents", "action"] = torch.zeros(1, 4, 4)
    nxt = env.step(td)["next"]
    info = nxt["agents", "info"]
    assert info["shield"][0, 0] and info["crash"][0, 0] and not info["obstacle_hit"][0, 0]
    assert nxt["terminated"][0] and nxt["info", "collision"][0]
    from pursuit.evaluation.evaluate import _collision_kind

    assert _collision_kind(nxt, 1).tolist() == [3]  # "shield" in COLLISION_KINDS


@functools.cache
def _stage5():
    m = load_map("stage5")
    return m, Planner(m), MapTables(m, visibility_range=60.0)


@pytest.mark.parametrize("length", [EnvConfig.centring_length, 0.0], ids=["saturating", "linear"])
def test_guidance_walks_on_the_stage5_map_keep_the_shield_distance(length):
    """Walkers start at voxel centres and fly 0.8 m steps (8 m/s x 0.1 s) along `direction` to a
    far goal: none comes within the default shield distance of an obstacle before its goal is one
    voxel away (the last leg aims straight at the goal), under the env's default pull and the
    linear one of 1/m."""
    m, planner, tables = _stage5()
    gen = torch.Generator().manual_seed(1)
    comp = m.largest_free_component().nonzero()
    src = tables.voxel_centre(comp[torch.randint(len(comp), (600,), generator=gen)])
    dst = tables.voxel_centre(comp[torch.randint(len(comp), (600,), generator=gen)])
    pos, done = src.clone(), torch.zeros(600, dtype=torch.bool)
    closest = torch.full((600,), float("inf"))
    for _ in range(2000):
        done |= (tables.voxel_of(pos) - tables.voxel_of(dst)).abs().amax(-1) <= 1
        if done.all():
            break
        leg = planner.direction(pos, dst, gain=1.0, length=length)
        pos = torch.where(done[:, None], pos, pos + 0.8 * leg)
        closest = torch.where(done, closest, torch.minimum(closest, tables.clearance(pos)))
    assert done.all(), "some walkers never reached their goal"
    assert closest.min() > 2.2, f"a walk came {closest.min():.2f} m from an obstacle"


def _target_and_rest():
    target = {"target_dp", "target_dv", "mode", "delay", "slot", "encirclement"}  # the gate zeroes these
    rows = [list(range(b.start, b.stop)) for b in OBS_LAYOUT]
    names = [b.name for b in OBS_LAYOUT]
    inside = [i for n, r in zip(names, rows) if n in target for i in r]
    guidance = [i for n, r in zip(names, rows) if n == "guidance" for i in r]
    rest = sorted(set(itertools.chain(*rows)) - set(inside))
    return inside, rest, guidance


@pytest.mark.parametrize("gated", [True, False])
def test_a_closed_gate_withholds_the_sighting_from_the_guidance(gated):
    """The same state, once with a sighting in the memory horizon and once never seen: under a
    closed training gate every channel but the blocks the gate transform zeroes is identical,
    guidance included; without the gate the guidance differs (the test can fail)."""
    env = _env(training_gate=gated)
    env.game.gate_tau = 0.999  # closed until the timeout on this small map
    env.set_seed(0)
    env.reset()
    state = env.state
    seen = state.clone()
    seen.ever_seen = torch.ones_like(state.ever_seen)
    seen.since_seen = torch.zeros_like(state.since_seen)
    # a sighting two voxels away from each pursuer, in a free direction the frontier goal is not
    seen.seen_pos = state.pos + torch.tensor([0.0, 0.0, 12.0])
    unseen = state.clone()
    unseen.ever_seen = torch.zeros_like(state.ever_seen)
    unseen.since_seen = torch.full_like(state.since_seen, 1 << 30)
    obs_seen, _ = env.game.observe(seen)
    obs_unseen, _ = env.game.observe(unseen)
    _, rest, guidance = _target_and_rest()
    if gated:
        assert torch.equal(obs_seen[..., rest], obs_unseen[..., rest])
    else:
        assert not torch.equal(obs_seen[..., guidance], obs_unseen[..., guidance])


def test_the_env_gate_and_the_gate_transform_agree_and_evaluation_builds_none():
    env = _env(num_envs=3, training_gate=True)
    env.game.gate_tau, env.game.gate_timeout_steps = 0.999, 5
    gate = VisibilityGate(0.999, timeout_steps=5)
    tenv = TransformedEnv(env, gate)
    tenv.set_seed(0)
    td = tenv.reset()
    seen = []
    for _ in range(8):
        assert torch.equal(gate.closed, env.game.gate_closed(env.state))
        seen.append(bool(gate.closed.any()))
        td["agents", "action"] = torch.zeros(3, 4, 4)
        td = tenv.step_mdp(tenv.step(td))
    assert seen[0] and not seen[-1]  # it was closed, then the timeout opened it

    from omegaconf import OmegaConf

    from pursuit.config import Config
    from pursuit.training.builders import make_env

    cfg = OmegaConf.merge(OmegaConf.structured(Config), {"env": {"map": "tiny"}})
    assert make_env(cfg, num_envs=1, training=True).base_env.game.training_gate
    evaluation = make_env(cfg, num_envs=1, training=False)
    assert not evaluation.base_env.game.training_gate
    assert not any(isinstance(t, VisibilityGate) for t in evaluation.transform)


def test_a_nan_action_is_read_as_zero_and_flagged():
    """Sub-env 0 gets NaN in pursuer 1's action; it moves exactly as with 0 on those axes, nothing
    becomes NaN, the flag says which pursuer, and sub-env 1 (the same action without NaN) is not
    flagged."""
    env = _env(num_envs=2)
    env.set_seed(0)
    td = env.reset()
    action = torch.full((2, 4, 4), 0.5)
    action[0, 1, 0] = float("nan")
    td["agents", "action"] = action
    ref = _env(num_envs=2)
    ref.set_seed(0)
    td_ref = ref.reset()
    clean = action.nan_to_num(0.0)
    td_ref["agents", "action"] = clean
    nxt, nxt_ref = env.step(td)["next"], ref.step(td_ref)["next"]
    assert torch.equal(env.state.pos, ref.state.pos)
    for key in (("agents", "observation"), ("agents", "reward"), "state"):
        assert not nxt[key].isnan().any()
        assert torch.equal(nxt[key], nxt_ref[key])
    flags = nxt["agents", "info", "nan_action"].squeeze(-1)
    assert flags.tolist() == [[False, True, False, False], [False] * 4]
    # The trainer counts them per batch (and says so in its log).
    from pursuit.training.logging_utils import nan_action_metrics

    assert nan_action_metrics(env.step(td)) == {"env/nan_actions": 1.0}
    assert nan_action_metrics(ref.step(td_ref)) == {"env/nan_actions": 0.0}


class _Hostile:
    """A pickle that would run code on load: weights_only=True must refuse it."""

    def __reduce__(self):
        return (print, ("hostile code ran",))


@pytest.mark.parametrize("damage", ["truncated", "hostile", "wrong_shape"])
def test_damaged_per_map_caches_are_rebuilt_with_a_warning(tmp_path, damage, capsys, monkeypatch):
    """Sensing, coverage and spawn tables: a cache file that is truncated, a pickle with code, or a
    tensor of the wrong size is rebuilt (with a RuntimeWarning naming it), and the rebuilt env
    gives the same first observation as one built on a clean cache."""
    m = load_map("tiny")
    planner = Planner(m)

    def build():
        sensing = Sensing(m, cache_dir=tmp_path)
        env = PursuitEnv({"map": "tiny"}, num_envs=2, voxel_map=m, planner=planner, sensing=sensing)
        env.set_seed(0)
        return env.reset()["agents", "observation"]

    monkeypatch.setenv("PURSUIT_CACHE_DIR", str(tmp_path))
    clean = build()
    files = [p for p in tmp_path.iterdir() if p.name.startswith(("sensing_", "env_coverage_", "env_starts_"))]
    assert len(files) == 3
    for path in files:
        if damage == "truncated":
            path.write_bytes(path.read_bytes()[:100])
        elif damage == "hostile":
            torch.save(_Hostile(), path)
        else:
            torch.save(torch.zeros(3, dtype=torch.int64), path)
    with pytest.warns(RuntimeWarning) as record:
        again = build()
    warned = " ".join(str(w.message) for w in record)
    assert all(p.name in warned for p in files), warned
    assert torch.equal(clean, again)
    assert "hostile code ran" not in capsys.readouterr().out
