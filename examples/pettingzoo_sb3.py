"""Train the four pursuers with Stable-Baselines3's PPO through the PettingZoo env.

SuperSuit turns the ``ParallelEnv`` into a vector env with one slot per pursuer, so one PPO
policy is shared by the four (parameter sharing, as IPPO); SB3 then trains it as any single-agent
policy. One game, the tiny map at Stage 1 by default: a minute-scale example of the way in, not a
recipe for results (``pursuit-train`` is the project's trainer).

    pip install 'pursuit[examples]'          # pettingzoo, gymnasium, supersuit, stable-baselines3
    python examples/pettingzoo_sb3.py --timesteps 20000
"""

from __future__ import annotations

import argparse

import supersuit as ss
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed

from pursuit.integrations.pettingzoo import PursuitParallelEnv


def make_env(args) -> PursuitParallelEnv:
    return PursuitParallelEnv(map=args.map, stage=args.stage, profile=args.profile,
                              env={"max_steps": args.max_steps})


def train(args) -> PPO:
    env = ss.pettingzoo_env_to_vec_env_v1(make_env(args))  # one slot per pursuer
    env = ss.concat_vec_envs_v1(env, 1, num_cpus=0, base_class="stable_baselines3")
    # Seeded here, not through PPO(seed=): SB3 would call the vector env's seed(), which
    # SuperSuit 3.11's ConcatVecEnv does not have (it seeds through reset), so the game is seeded
    # through SuperSuit's own env below SB3's wrapper, and SB3's generators by its helper.
    set_random_seed(args.seed)
    env.venv.reset(seed=args.seed)
    model = PPO("MlpPolicy", env, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=4,
                learning_rate=3e-4, verbose=0, device="cpu")
    model.learn(total_timesteps=args.timesteps)
    return model


def evaluate(model: PPO, args, episodes: int) -> list[str]:
    """Greedy episodes of the trained policy through the PettingZoo env: each one's outcome."""
    env, outcomes = make_env(args), []
    for episode in range(episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        while env.agents:
            actions = {a: model.predict(obs[a], deterministic=True)[0] for a in env.agents}
            obs, _, _, _, infos = env.step(actions)
        info = infos[env.possible_agents[0]]
        outcomes.append("success" if info["success"] else "collision" if info["collision"] else "timeout")
        print(f"episode {episode}: {outcomes[-1]} after {info['episode_steps']} steps, "
              f"team return {info['episode_return']:.2f}")
    env.close()
    return outcomes


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="tiny")
    parser.add_argument("--stage", type=int, default=1)
    parser.add_argument("--profile", default="lite")
    parser.add_argument("--max-steps", type=int, default=200, help="episode time limit (env steps)")
    parser.add_argument("--timesteps", type=int, default=20_000, help="SB3 timesteps (agent steps)")
    parser.add_argument("--n-steps", type=int, default=256, help="PPO rollout length per slot")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--episodes", type=int, default=3, help="greedy evaluation episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--save", default=None, help="where to save the SB3 model (.zip)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)  # the env's step is many small ops (docs/performance.md, "Threads")
    model = train(args)
    if args.save:
        model.save(args.save)
    evaluate(model, args, args.episodes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
