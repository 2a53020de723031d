"""Learning benchmark: OURS-LITE on Stage 1 of the full Stage-5 map, against wall time.

    .venv/bin/python benchmarks/learning.py [--minutes 30] [--keep DIR] [extra pursuit-train overrides ...]

Trains with the default settings (plus any overrides) for a wall-clock budget, or until
``train.total_frames`` (50 M by default, more than 30 minutes here; an lr schedule runs over it,
so ``+experiment=explore`` sets its own), then prints the success rate against frames and wall
time. "success" is the training success rate over the curriculum's window of recent episodes (the
last 200 by default), so it is a stochastic policy's.
Then the final checkpoint is evaluated as SPEC §9 evaluates (no gate, one episode in each of
``--eval-episodes`` sub-envs, outside the training budget), with greedy actions and with sampled
ones (the training policy's), and for reference the untrained policy (the run's initial weights).
SPEC §10 target: >= 0.8 success within 30 minutes on this 2-core CPU, judged on that evaluation
(greedy or sampled, whichever is higher): the window is a moving policy's, over a few hundred
episodes, and it lags.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from pursuit.evaluation.evaluate import run_episodes
from pursuit.training.builders import make_env, make_policy, policy_from_checkpoint, set_stage
from pursuit.training.train import CONF_DIR, train

TARGET = 0.8


def read(out: Path, name: str) -> dict[int, float]:
    path = next(out.glob(f"csv/*/scalars/{name}.csv"))
    return {int(step): float(value) for step, value in csv.reader(path.read_text().splitlines())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--rows", type=int, default=20, help="rows of the printed curve")
    parser.add_argument("--eval-episodes", type=int, default=200, help="evaluation episodes per policy")
    parser.add_argument("--keep", type=Path, default=None,
                        help="write the run (checkpoints, csv logs) here instead of a temporary folder")
    parser.add_argument("overrides", nargs="*", help="pursuit-train overrides, e.g. train.num_envs=64")
    args = parser.parse_args()
    overrides = [
        "baseline=ours_lite", "logger=csv", "env.map=stage5", "train.curriculum.start_stage=1",
        "train.curriculum.final_stage=1", f"train.time_limit_min={args.minutes}",
        "train.progress=false", *args.overrides,
    ]
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.keep if args.keep is not None else Path(tmp)
        train(cfg, out)
        recent, batch, elapsed = (read(out, n) for n in
                                  ("curriculum/recent_success", "episode/success", "time/elapsed_s"))
        final, final_cfg = policy_from_checkpoint(out / "checkpoints" / "last.pt")
    evaluations = {
        "final policy, greedy": evaluate(final, final_cfg, args.eval_episodes, deterministic=True),
        "final policy, sampled": evaluate(final, final_cfg, args.eval_episodes, deterministic=False),
    }
    torch.manual_seed(cfg.seed)  # the initial weights of the trained run
    untrained = make_policy(cfg, make_env(cfg, 1, training=False))
    evaluations["untrained policy, greedy"] = evaluate(untrained, cfg, args.eval_episodes, deterministic=True)
    steps = sorted(recent)
    print(f"OURS-LITE, Stage 1 of the Stage-5 map, {args.minutes} min budget; overrides: {args.overrides}")
    print(f"{'frames':>12} {'wall s':>8} {'batch success':>14} {'recent success':>15}")
    for step in steps[:: max(1, len(steps) // args.rows)] + steps[-1:]:
        print(f"{step:>12} {elapsed[step]:>8.0f} {batch[step]:>14.3f} {recent[step]:>15.3f}")
    # The window holds the last episodes begun in the stage (pursuit.training.curriculum.Curriculum), so it
    # lags; its first crossing of the target is printed for the curve, and the target is judged on
    # the evaluation.
    reached = next((s for s in steps if recent[s] >= TARGET), None)
    crossing = f"first at {reached} frames, {elapsed[reached]:.0f} s" if reached is not None else "never"
    print(f"training window success >= {TARGET}: {crossing}; final {recent[steps[-1]]:.3f} "
          f"after {elapsed[steps[-1]]:.0f} s")
    for name, rates in evaluations.items():
        print(f"{name}, {args.eval_episodes} episodes of Stage 1: "
              f"success {rates['success']:.3f}, collision {rates['collision']:.3f}, "
              f"timeout {rates['timeout']:.3f}, mean steps of successes {rates['steps']:.0f}")
    best = max(evaluations[f"final policy, {mode}"]["success"] for mode in ("greedy", "sampled"))
    verdict = "met" if best >= TARGET else "not met"
    print(f"target: evaluation success >= {TARGET} after {args.minutes:g} min: {verdict} ({best:.3f})")


def evaluate(policy, cfg, episodes: int, deterministic: bool) -> dict[str, float]:
    env = make_env(cfg, episodes, training=False)
    set_stage(env, 1)
    env.set_seed(12345)
    out = run_episodes(env, policy, cfg.env.max_steps, deterministic=deterministic)
    rates = {k: float(out[k].float().mean()) for k in ("success", "collision", "timeout")}
    won = out["success"]
    rates["steps"] = float(out["steps"][won].float().mean()) if bool(won.any()) else float("nan")
    return rates


if __name__ == "__main__":
    main()
