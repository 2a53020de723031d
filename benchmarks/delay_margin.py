"""The guidance's centring loop under an action delay: the stability bound and GUIDANCE's delay sweep.

    .venv/bin/python benchmarks/delay_margin.py --length 2.0 0 [--gain 1.0] [--episodes 200 --seed 100]

A pursuer flying the planner's `direction` at full speed (8 m/s, 0.1 s steps) corrects a small
offset from the path's centre line as e(t+1) = e(t) - a e(t-d) with a = slope x 0.8 m when its
commands arrive d steps late, the slope being the pull's at the line (1 / env.centring_length for
the saturating pull, env.centring_gain for the linear one, length 0); that loop is stable only for
a < 2 sin(pi / (2 (2d + 1))) (docs/planner.md, "Delay"). For each pull this prints the per-step
growth of the loop's slowest mode (the largest root of z^(d+1) - z^d + a, above 1: divergent) at
delays 1-3, then plays the `delay` suite with GUIDANCE (the prior flown alone,
pursuit.baselines.guidance) under that pull and prints its success and collision. Use development
evaluation seeds (100 and up) to choose anything. A measurement, not a target.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from pursuit.config import CONF_DIR
from pursuit.env.config import EnvConfig
from pursuit.evaluation.config import register_configs
from pursuit.evaluation.evaluate import evaluate_suite
from pursuit.evaluation.policies import scripted_source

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
    parser.add_argument("--length", type=float, nargs="+", default=[EnvConfig.centring_length, 0.0],
                        help="env.centring_length values (m); 0 is the linear pull at --gain")
    parser.add_argument("--gain", type=float, default=1.0, help="env.centring_gain of the linear pull")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        suite = compose("eval", overrides=["suite=delay"]).suite
    for length in args.length:
        slope = 1.0 / length if length else args.gain
        a = slope * STEP_M
        bounds = ", ".join(f"d={d}: {growth(a, d):.3f} (bound a < {bound(d):.3f})" for d in (1, 2, 3))
        pull = f"saturating, length {length} m" if length else f"linear, gain {args.gain}/m"
        print(f"{pull}: slope {slope:.2f}/m, a = {a:.2f}; slowest mode per step: {bounds}")
        overrides = {"centring_length": length, "centring_gain": args.gain}
        with tempfile.TemporaryDirectory() as out:
            evaluate_suite(scripted_source("guidance"), suite, Path(out), episodes=args.episodes,
                           seeds=[args.seed], env_overrides=overrides, log=lambda line: print("  " + line))


if __name__ == "__main__":
    main()
