"""The numpy and PettingZoo forms of the game against the TorchRL env they wrap.

At ``--num-envs`` sub-envs (256 by default), random actions in [-1, 1] and auto-reset of finished
sub-envs: `PursuitVecEnv.step` (numpy actions in, numpy observations, rewards, flags and the
root info out) against the TorchRL env's ``step_and_maybe_reset`` with the same actions as
tensors. At one sub-env: `PursuitParallelEnv.step` (dicts of per-agent arrays, per-agent infos)
against the same one-sub-env TorchRL env. Rounds alternate between the forms; each form keeps its
best round. Prints env-steps/s (steps x sub-envs per second) and the wrapper's share of the time.

    python benchmarks/pettingzoo_throughput.py                        # Stage 5 map, 256 sub-envs
    python benchmarks/pettingzoo_throughput.py --map tiny --num-envs 1024 --rounds 5
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from pursuit.env.keys import ACTION
from pursuit.integrations.vector import PursuitVecEnv


def time_torchrl(env, steps: int, warmup: int, generator) -> float:
    td = env.reset()
    shape = env.full_action_spec[ACTION].shape
    actions = [torch.rand(shape, generator=generator) * 2 - 1 for _ in range(steps + warmup)]
    for action in actions[:warmup]:
        _, td = env.step_and_maybe_reset(td.set(ACTION, action))
    start = time.perf_counter()
    for action in actions[warmup:]:
        _, td = env.step_and_maybe_reset(td.set(ACTION, action))
    return env.batch_size[0] * steps / (time.perf_counter() - start)


def time_vector(vec: PursuitVecEnv, steps: int, warmup: int, rng) -> float:
    vec.reset()
    shape = (vec.num_envs, vec.n_agents, vec.action_dim)
    actions = [rng.uniform(-1, 1, shape).astype(np.float32) for _ in range(steps + warmup)]
    for action in actions[:warmup]:
        vec.step(action)
    start = time.perf_counter()
    for action in actions[warmup:]:
        vec.step(action)
    return vec.num_envs * steps / (time.perf_counter() - start)


def time_parallel(env, steps: int, warmup: int, rng) -> float:
    env.reset()
    start = None
    for i in range(steps + warmup):
        if i == warmup:
            start = time.perf_counter()
        if not env.agents:
            env.reset()
        env.step({a: rng.uniform(-1, 1, 4).astype(np.float32) for a in env.agents})
    return steps / (time.perf_counter() - start)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="stage5")
    parser.add_argument("--stage", type=int, default=5)
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--no-parallel", action="store_true", help="skip the one-sub-env ParallelEnv")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    options = {"map": args.map, "stage": args.stage}
    vec = PursuitVecEnv(args.num_envs, **options)
    vec.reset(seed=0)
    generator, rng = torch.Generator().manual_seed(0), np.random.default_rng(0)
    best = {"torchrl": 0.0, "vector": 0.0}
    for _ in range(args.rounds):
        best["torchrl"] = max(best["torchrl"], time_torchrl(vec.env, args.steps, args.warmup, generator))
        best["vector"] = max(best["vector"], time_vector(vec, args.steps, args.warmup, rng))
    print(f"{args.num_envs} sub-envs, {args.map} stage {args.stage}: TorchRL {best['torchrl']:,.0f} "
          f"env-steps/s, PursuitVecEnv {best['vector']:,.0f} ({best['vector'] / best['torchrl']:.3f}x)")
    if args.no_parallel:
        return
    from pursuit.integrations.pettingzoo import PursuitParallelEnv

    single = PursuitParallelEnv(**options)
    single.reset(seed=0)
    one = {"torchrl": 0.0, "parallel": 0.0}
    for _ in range(args.rounds):
        reference = time_torchrl(single.torchrl_env, args.steps, args.warmup, generator)
        one["torchrl"] = max(one["torchrl"], reference)
        one["parallel"] = max(one["parallel"], time_parallel(single, args.steps, args.warmup, rng))
    print(f"1 sub-env: TorchRL {one['torchrl']:,.0f} env-steps/s, PursuitParallelEnv {one['parallel']:,.0f} "
          f"({one['parallel'] / one['torchrl']:.3f}x)")


if __name__ == "__main__":
    main()
