"""The guidance's centring loop under an action delay: the stability bound and GUIDANCE's delay sweep.

    .venv/bin/python benchmarks/delay_margin.py --gain 1.0 0.5 [--episodes 200 --seed 0]

A pursuer flying the planner's `direction` at full speed (8 m/s, 0.1 s steps) corrects its offset
from the path's centre line as e(t+1) = e(t) - a e(t-d) with a = CENTRING_GAIN x 0.8 m when its
commands arrive d steps late; that loop is stable only for a < 2 sin(pi / (2 (2d + 1)))
(docs/planner.md). For each centring gain this prints the per-step growth of the loop's slowest
mode (the largest root of z^(d+1) - z^d + a, above 1: divergent) at delays 1-3, then plays the
`delay` suite with GUIDANCE (the prior flown alone, pursuit.baselines.guidance) at that gain and
prints its success and collision. The gain is patched in this process only: the game of record
keeps 1/m. A measurement, not a target.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

import pursuit.planner as planner
from pursuit.config import CONF_DIR
from pursuit.env.config import EnvConfig
from pursuit.eval_config import register_configs
from pursuit.evaluate import evaluate_suite
from pursuit.policies import scripted_source

STEP_M = EnvConfig.max_speed[0] * EnvConfig.dt  # metres per step at full forward speed (0.8)


def growth(a: float, d: int) -> float:
    coeffs = np.zeros(d + 2)
    coeffs[0], coeffs[1] = 1.0, -1.0
    coeffs[-1] += a
    return float(np.abs(np.roots(coeffs)).max())


def bound(d: int) -> float:
    """The largest stable a at delay d."""
    return float(2 * np.sin(np.pi / (2 * (2 * d + 1))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gain", type=float, nargs="+", default=[1.0, 0.5])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        suite = compose("eval", overrides=["suite=delay"]).suite
    for gain in args.gain:
        a = gain * STEP_M
        bounds = ", ".join(f"d={d}: {growth(a, d):.3f} (bound a < {bound(d):.3f})" for d in (1, 2, 3))
        print(f"CENTRING_GAIN {gain}/m, a = {a:.2f}; slowest mode per step: {bounds}")
        planner.CENTRING_GAIN = gain
        with tempfile.TemporaryDirectory() as out:
            evaluate_suite(scripted_source("guidance"), suite, Path(out), episodes=args.episodes,
                           seeds=[args.seed], log=lambda line: print("  " + line))


if __name__ == "__main__":
    main()
