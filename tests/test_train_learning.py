"""Learning: on a small open map with a slow evader, training clearly beats the untrained policy.

Both policies are judged the same way, independently of the training log: the first episode of each
of 64 sub-envs, actions at the distribution's mode, counted as a success when the env's root
``("info", "success")`` flag is set on the step it ends.
"""

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.envs.utils import ExplorationType, set_exploration_type

from pursuit.training.builders import make_env, make_policy, policy_from_checkpoint
from pursuit.training.train import CONF_DIR, train
from pursuit.world.maps import tiny_map

EPISODES = 64


def first_episode_success(cfg, policy, seed: int) -> float:
    env = make_env(cfg, EPISODES, training=False)
    env.set_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(cfg.env.max_steps, policy, break_when_any_done=False)
    done = rollout["next", "done"].squeeze(-1)  # [env, time]
    success = rollout["next", "info", "success"].squeeze(-1)
    first_done = torch.where(done.any(-1), done.float().argmax(-1), done.shape[-1] - 1)
    return success.gather(-1, first_done[:, None]).float().mean().item()


@pytest.mark.slow
def test_training_beats_the_untrained_policy(tmp_path):
    # An open 16x16x6 map (4 % occupied) and a 1 m/s evader: a task a minute of CPU can learn.
    # 24,576 frames (measured 2026-12-22, untrained 0.000): seed 1 reaches 0.562; at 16,384 frames
    # seeds 0 / 1 reach 0.656 / 0.422, at 57,344 seed 0 0.781.
    map_path = tmp_path / "open_tiny.npz"
    tiny_map(seed=0, density=0.04).save(map_path)
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=[
            "+experiment=tiny", f"env.map={map_path}", "env.evader_speed=1.0", "env.max_steps=150",
            "train.num_envs=32", "train.rollout_steps=32", "train.total_frames=24576", "train.num_epochs=4",
            "train.minibatch_size=256", "train.lr=1e-3", "train.checkpoint_every=0",
            "model.actor_cells=[64,64]", "model.critic_cells=[64,64]", "train.curriculum.final_stage=1",
            "seed=0",
        ])
    torch.manual_seed(0)
    untrained = make_policy(cfg, make_env(cfg, 1, training=False))
    before = first_episode_success(cfg, untrained, seed=123)

    train(cfg, tmp_path / "run")
    trained, _ = policy_from_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    after = first_episode_success(cfg, trained, seed=123)
    print(f"success before {before:.3f}, after {after:.3f}")
    assert after >= before + 0.25, (before, after)
