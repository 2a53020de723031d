"""Chase starts: what building the pool costs and what its snapshots are.

    .venv/bin/python benchmarks/chase_starts.py [pursuit-train overrides ...]

Composes the training config (``+experiment=paper_cpu`` unless overrides say otherwise), builds
the chase-start pool at the run's start stage as training does (pursuit/training/chase_starts.py)
and prints the time it took, the snapshots' episode steps (how far into an episode the prior's
team first sees the evader), their explored ratios and the distance from the nearest pursuer to
the evader. Then it flies the prior greedily from every snapshot (ungated, as evaluation flies it)
until each chase ends and prints how they ended and the chase lengths of its captures, and the
values the chase-length rules give ``algorithm.gamma`` and ``train.chase_starts.max_steps``
(docs/training.md).
"""

from __future__ import annotations

import sys
import time

import torch
from hydra import compose, initialize_config_dir

from pursuit.baselines.priors import make_prior
from pursuit.config import observation_blocks
from pursuit.env.keys import ACTION, OBS
from pursuit.training.builders import make_env, set_stage
from pursuit.training.chase_starts import build_pool
from pursuit.training.train import CONF_DIR


@torch.no_grad()
def fly_chases(cfg, pool, stage: int) -> dict:
    """The prior flown greedily from as many snapshots as the pool holds (drawn from it, as training
    draws them) until each episode ends: outcome counts and the steps from snapshot to capture."""
    n = pool.batch_size[0]
    env = make_env(cfg, n, "cpu", training=False)
    env.base_env.set_evader_mix(cfg.train.evader_geodesic_fraction)
    set_stage(env, stage)
    env.base_env.set_chase_starts(pool, 1.0)
    env.set_seed(12345)
    prior = make_prior(cfg.env, cfg.model, observation_blocks(cfg))
    td = env.reset()  # every sub-env from a snapshot drawn from the pool
    start = env.base_env.state.step.clone()
    ended = torch.zeros(n, dtype=torch.bool)
    outcome = {"success": 0, "collision": 0, "timeout": 0}
    lengths = []
    while not bool(ended.all()):
        td.set(ACTION, prior.command(td.get(OBS)))
        td = env.step(td)
        info = td.get(("next", "info"))
        done = td.get(("next", "done")).reshape(-1) & ~ended
        for key in outcome:
            outcome[key] += int((info.get(key).reshape(-1) & done).sum())
        captured = info.get("success").reshape(-1) & done
        lengths += (env.base_env.state.step[captured] - start[captured]).tolist()
        ended |= done
        td = td.get("next")
    return {"outcome": outcome, "capture_steps": torch.tensor(lengths, dtype=torch.float32)}


def main() -> None:
    overrides = sys.argv[1:] or ["+experiment=paper_cpu", "train.curriculum.start_stage=5"]
    if not any(o.startswith("train.chase_starts.fraction") for o in overrides):
        overrides.append("train.chase_starts.fraction=0.5")
    torch.set_num_threads(1)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=overrides)
    stage = int(cfg.train.curriculum.start_stage)
    start = time.perf_counter()
    counts: dict = {}
    pool = build_pool(cfg, stage, "cpu", counts)
    seconds = time.perf_counter() - start
    q = torch.tensor([0.1, 0.5, 0.9])
    steps = pool.step.float()
    near = pool.dist.amin(-1)
    print(f"pool of {pool.batch_size[0]} snapshots at stage {stage} in {seconds:.1f} s "
          f"(prior {cfg.model.prior}, evader {cfg.env.evader_policy}, "
          f"geodesic share {cfg.train.evader_geodesic_fraction})")
    print(f"  episodes of the rollout: {counts} (sighted: the team saw the evader before the episode "
          f"ended or ran {cfg.env.max_steps} steps)")
    for name, values in (("episode step", steps), ("explored ratio", pool.explored_ratio),
                         ("nearest pursuer (m)", near)):
        lo, mid, hi = torch.quantile(values.float(), q).tolist()
        print(f"  {name:20s} p10 {lo:8.2f}  median {mid:8.2f}  p90 {hi:8.2f}")
    start = time.perf_counter()
    chases = fly_chases(cfg, pool, stage)
    out, steps = chases["outcome"], chases["capture_steps"]
    print(f"the prior from each snapshot ({time.perf_counter() - start:.1f} s): {out}")
    if steps.numel():
        lo, mid, hi = torch.quantile(steps, q).tolist()
        print(f"  steps from snapshot to capture: p10 {lo:.0f}  median {mid:.0f}  p90 {hi:.0f}")
        # The horizon rules of docs/training.md: gamma looks one median chase ahead
        # (1 / (1 - gamma) = median), and a chase-start episode runs about two of them.
        print(f"  by the chase-length rules: algorithm.gamma={1 - 1 / mid:.4f} "
              f"train.chase_starts.max_steps={2 * round(mid)}")


if __name__ == "__main__":
    main()
