"""How much of the guidance prior survives the exploration noise: the untrained residual actor
of `+experiment=paper_cpu`, sampled, on Stage 1 of the Stage-5 map, per exploration std.

    python benchmarks/prior_noise.py                      # stds 0.3 0.2 0.1 0.05, 128 episodes each
    python benchmarks/prior_noise.py --stds 0.1 0.05 --episodes 256 [--key model.init_std]

The first rule for the preset's `model.explore_std` (action units, the residual actor's action
form) was the largest std whose sampled success keeps two thirds of GUIDANCE's greedy success
there (0.2); the preset now takes 0.05, chosen on Stage-5 development runs
(conf/experiment/paper_cpu.yaml says why). This prints GUIDANCE's greedy success, then the sampled
one per std. `--key model.init_std` with `model.prior_form=pre_tanh` in `--extra` measures the
earlier preset's rule.
"""

from __future__ import annotations

import argparse
import time

import torch
from hydra import compose, initialize_config_dir
from learning import evaluate  # benchmarks/learning.py: Stage 1, env seed 12345

from pursuit.config import CONF_DIR
from pursuit.training.builders import make_env, make_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stds", type=float, nargs="+", default=[0.3, 0.2, 0.1, 0.05])
    parser.add_argument("--key", default="model.explore_std")
    parser.add_argument("--extra", nargs="*", default=[], help="more config overrides")
    parser.add_argument("--episodes", type=int, default=128)
    parser.add_argument("--seed", type=int, default=0, help="torch seed of the initial weights")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"untrained residual actor (+experiment=paper_cpu), sampled, {args.episodes} Stage-1 episodes")
    print(f"{args.key:>18} {'success':>8} {'collision':>10} {'timeout':>8} {'wall s':>7}")
    for std in [None, *args.stds]:  # None: greedy (GUIDANCE itself, for the action form)
        overrides = ["+experiment=paper_cpu", *args.extra] + ([f"{args.key}={std}"] if std else [])
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
            cfg = compose("config", overrides=overrides)
        torch.manual_seed(args.seed)
        policy = make_policy(cfg, make_env(cfg, 1, training=False))
        start = time.perf_counter()
        rates = evaluate(policy, cfg, args.episodes, deterministic=std is None)
        label = "greedy" if std is None else f"{std:g}"
        print(f"{label:>18} {rates['success']:>8.3f} {rates['collision']:>10.3f} {rates['timeout']:>8.3f} "
              f"{time.perf_counter() - start:>7.0f}", flush=True)


if __name__ == "__main__":
    main()
