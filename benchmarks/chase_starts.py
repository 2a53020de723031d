"""Chase starts: what building the pool costs and what its snapshots are.

    .venv/bin/python benchmarks/chase_starts.py [pursuit-train overrides ...]

Composes the training config (``+experiment=paper_cpu`` unless overrides say otherwise), builds
the chase-start pool at the run's start stage as training does (pursuit/training/chase_starts.py)
and prints the time it took, the snapshots' episode steps (how far into an episode the prior's
team first sees the evader), their explored ratios and the distance from the nearest pursuer to
the evader.
"""

from __future__ import annotations

import sys
import time

import torch
from hydra import compose, initialize_config_dir

from pursuit.training.chase_starts import build_pool
from pursuit.training.train import CONF_DIR


def main() -> None:
    overrides = sys.argv[1:] or ["+experiment=paper_cpu", "train.curriculum.start_stage=5"]
    if not any(o.startswith("train.chase_starts.fraction") for o in overrides):
        overrides.append("train.chase_starts.fraction=0.5")
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=overrides)
    stage = int(cfg.train.curriculum.start_stage)
    start = time.perf_counter()
    pool = build_pool(cfg, stage, "cpu")
    seconds = time.perf_counter() - start
    q = torch.tensor([0.1, 0.5, 0.9])
    steps = pool.step.float()
    near = pool.dist.amin(-1)
    print(f"pool of {pool.batch_size[0]} snapshots at stage {stage} in {seconds:.1f} s "
          f"(prior {cfg.model.prior}, evader {cfg.env.evader_policy}, "
          f"geodesic share {cfg.train.evader_geodesic_fraction})")
    for name, values in (("episode step", steps), ("explored ratio", pool.explored_ratio),
                         ("nearest pursuer (m)", near)):
        lo, mid, hi = torch.quantile(values.float(), q).tolist()
        print(f"  {name:20s} p10 {lo:8.2f}  median {mid:8.2f}  p90 {hi:8.2f}")


if __name__ == "__main__":
    main()
