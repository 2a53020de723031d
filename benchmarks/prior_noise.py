"""How much of the guidance prior survives the initial policy noise: the untrained residual actor
of `+experiment=paper_cpu`, sampled, on Stage 1 of the Stage-5 map, per initial std.

    python benchmarks/prior_noise.py                      # stds 1.0 0.3 0.2 0.1, 128 episodes each
    python benchmarks/prior_noise.py --stds 0.1 0.05 --episodes 256

The preset's `model.init_std` is the largest std whose sampled success keeps two thirds of the
guidance's greedy Stage-1 success (0.86, docs/results.md); this prints the figures that rule reads.
"""

from __future__ import annotations

import argparse
import time

import torch
from hydra import compose, initialize_config_dir
from learning import evaluate  # benchmarks/learning.py: Stage 1, env seed 12345

from pursuit.builders import make_env, make_policy
from pursuit.config import CONF_DIR


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stds", type=float, nargs="+", default=[1.0, 0.3, 0.2, 0.1])
    parser.add_argument("--episodes", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0, help="torch seed of the initial weights")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"untrained residual actor (+experiment=paper_cpu), sampled, {args.episodes} Stage-1 episodes")
    print(f"{'init_std':>9} {'success':>8} {'collision':>10} {'timeout':>8} {'wall s':>7}")
    for std in args.stds:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            cfg = compose("config", overrides=["+experiment=paper_cpu", f"model.init_std={std}"])
        torch.manual_seed(args.seed)
        policy = make_policy(cfg, make_env(cfg, 1, training=False))
        start = time.perf_counter()
        rates = evaluate(policy, cfg, args.episodes, deterministic=False)
        print(f"{std:>9g} {rates['success']:>8.3f} {rates['collision']:>10.3f} {rates['timeout']:>8.3f} "
              f"{time.perf_counter() - start:>7.0f}")


if __name__ == "__main__":
    main()
