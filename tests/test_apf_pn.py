"""APF+PN: the controller's geometry on hand-built observations, its bounds, and a capture in the env."""

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from tensordict import TensorDict

from pursuit.baselines.apf_pn import ApfPnController, make_apf_pn_policy
from pursuit.env.layout import BLOCKS, OBS_DIM
from pursuit.world.voxel_map import NEIGHBOUR_OFFSETS


def ray(offset):
    return int((NEIGHBOUR_OFFSETS == torch.tensor(offset)).all(-1).nonzero())


def open_space_obs(n=1):
    """No obstacle in range, no teammate alive, searching with guidance straight ahead."""
    obs = torch.zeros(n, OBS_DIM)
    obs[:, BLOCKS["lidar"].slice] = 1.0
    obs[:, BLOCKS["guidance"].slice] = torch.tensor([1.0, 0.0, 0.0])
    obs[:, BLOCKS["delay"].slice] = 1.0
    return obs


def seen(obs, dp_metres, dv=(0.0, 0.0, 0.0)):
    obs = obs.clone()
    obs[:, BLOCKS["target_dp"].slice] = torch.tensor(dp_metres) / 60.0
    obs[:, BLOCKS["target_dv"].slice] = torch.tensor(dv) / 10.0
    obs[:, BLOCKS["mode"].slice] = 1.0
    obs[:, BLOCKS["delay"].slice] = 0.0
    return obs


controller = ApfPnController()


def test_searching_follows_guidance_at_full_forward_speed():
    action = controller(open_space_obs())[0]
    torch.testing.assert_close(action, torch.tensor([1.0, 0.0, 0.0, 0.0]))


def test_seen_evader_ahead_is_chased_along_the_line_of_sight():
    obs = open_space_obs()
    obs[:, BLOCKS["guidance"].slice] = torch.tensor([0.0, -1.0, 0.0])  # guidance disagrees: PN wins
    action = controller(seen(obs, [30.0, 0.0, 0.0]))[0]
    torch.testing.assert_close(action, torch.tensor([1.0, 0.0, 0.0, 0.0]))


def test_evader_to_the_left_turns_left_and_strafes_left():
    action = controller(seen(open_space_obs(), [0.0, 20.0, 0.0]))[0]
    assert action[1] > 0.9 and action[3] == 1.0
    assert abs(action[0]) < 1e-6


def test_pn_lateral_term_cancels_the_line_of_sight_rate():
    # Evader ahead crossing to the left at 2 m/s relative: the command's lateral part matches it.
    action = controller(seen(open_space_obs(), [40.0, 0.0, 0.0], dv=(0.0, 2.0, 0.0)))[0]
    velocity = action[:3] * torch.tensor([8.0, 4.0, 3.0])
    assert velocity[1] / velocity[0] == pytest.approx(2.0 / 8.0, rel=1e-5)


def test_stale_sighting_falls_back_to_guidance():
    obs = seen(open_space_obs(), [0.0, 20.0, 0.0])
    obs[:, BLOCKS["delay"].slice] = 0.5
    torch.testing.assert_close(controller(obs)[0], torch.tensor([1.0, 0.0, 0.0, 0.0]))


def test_wall_ahead_pushes_back():
    obs = open_space_obs()
    obs[:, ray((1, 0, 0))] = 2.0 / 30.0  # 2 m to a wall straight ahead
    assert controller(obs)[0, 0] < 0


def test_floor_below_lifts():
    obs = open_space_obs()
    obs[:, [ray((dx, dy, -1)) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]] = 3.0 / 30.0
    action = controller(obs)[0]
    assert action[2] > 0.5


def test_close_alive_teammate_repels_and_dead_one_does_not():
    obs = open_space_obs()
    mates = BLOCKS["teammates"].start
    obs[:, mates : mates + 3] = torch.tensor([0.0, 3.0, 0.0]) / 60.0  # teammate 3 m to the left
    obs[:, mates + 7] = 1.0
    assert controller(obs)[0, 1] < -0.5
    obs[:, mates + 7] = 0.0
    assert controller(obs)[0, 1] == 0.0


@given(st.integers(0, 2**31 - 1), st.floats(0.01, 3.0))
def test_commands_are_finite_and_within_bounds(seed, scale):
    g = torch.Generator().manual_seed(seed)
    obs = (torch.rand(64, OBS_DIM, generator=g) * 2 - 1) * scale
    obs[:, BLOCKS["lidar"].slice] = obs[:, BLOCKS["lidar"].slice].abs().clamp(0, 1)
    obs[:8] = 0.0  # degenerate: everything zero (touching walls, no guidance)
    action = controller(obs)
    assert torch.isfinite(action).all()
    assert (action.abs() <= 1.0).all()


def test_policy_module_writes_agent_actions_and_rejects_masked_observations():
    policy = make_apf_pn_policy()
    td = TensorDict({("agents", "observation"): open_space_obs(8).reshape(2, 4, OBS_DIM)}, batch_size=[2])
    assert policy(td)["agents", "action"].shape == (2, 4, 4)
    with pytest.raises(ValueError, match="full 83-D observation"):
        policy(TensorDict({("agents", "observation"): torch.zeros(2, 4, 50)}, batch_size=[2]))


def test_captures_a_slow_evader_in_open_space(tmp_path):
    pytest.importorskip("pursuit.world.sensing", reason="the env needs pursuit.world.sensing")
    from pursuit.env import PursuitEnv
    from pursuit.evaluation.evaluate import run_episodes
    from pursuit.evaluation.policies import RandomPolicy
    from pursuit.world.voxel_map import VoxelMap

    occupied = np.zeros((16, 16, 6), dtype=bool)
    occupied[7:9, 7:9, :2] = True  # one small pillar, so the map is not degenerate
    VoxelMap(torch.from_numpy(occupied), voxel_size=6.0, meta={"generator": "test"}).save(tmp_path / "o.npz")
    config = {"map": str(tmp_path / "o.npz"), "stage": 1, "evader_speed": 2.0, "evader_policy": "random",
              "max_steps": 200}  # fmt: skip
    env = PursuitEnv(config, num_envs=16)
    env.set_seed(0)
    apf = run_episodes(env, make_apf_pn_policy(env.config), 200)
    assert apf["success"].float().mean() >= 0.9 and not apf["collision"].any()
    env.set_seed(0)
    random = run_episodes(env, RandomPolicy((16, 4, 4)), 200)  # the same episodes, uncontrolled
    assert random["success"].float().mean() <= 0.25


@pytest.mark.parametrize("name, guidance", [("apf_pn", "euclidean"), ("apf_pn_g", "geodesic")])
def test_apf_pn_is_local_and_apf_pn_g_follows_the_geodesic_guidance(name, guidance):
    """SPEC §8: APF+PN is the paper's local controller (straight-line attraction between
    sightings), APF+PN+G the same controller on the geodesic guidance; from Python and from the
    command line alike."""
    from hydra import compose, initialize_config_dir

    from pursuit.config import CONF_DIR
    from pursuit.evaluation.config import register_configs
    from pursuit.evaluation.policies import scripted_source

    assert scripted_source(name).env_config.guidance == guidance
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("eval", overrides=[f"baseline={name}"])
    assert cfg.baseline.name == name and cfg.env.guidance == guidance
