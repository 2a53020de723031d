"""Evaluation throughput on the `main` suite (SPEC §10: 3 x 500 Stage-5 episodes within 15 minutes).

    python benchmarks/eval_throughput.py                      # APF+PN, 500 episodes x 3 seeds
    python benchmarks/eval_throughput.py --episodes 100 --seeds 1
    python benchmarks/eval_throughput.py --checkpoint outputs/train/.../checkpoints/last.pt

    python benchmarks/eval_throughput.py --checkpoint models/ours_lite_s0 --seeds 1 --compare
    python benchmarks/eval_throughput.py --checkpoint models/ours_lite_s0 --suite speed --episodes 200 \
        --seeds 1 --compare pack

Prints two figures beside the target:
- measured: the wall time of the suite for the chosen policy, and its episodes/s (with ``--compare``,
  lockstep and compacted batches, same episodes, one after the other, and their ratio; with
  ``--compare pack`` on a sweep suite, its settings one at a time and packed into one batch);
- worst case: the time of one batched step at num_envs = episodes (random actions, episodes not
  allowed to end early) x 3000 steps x seeds, i.e. a policy whose every batch holds one timeout.
  A lockstep batch runs until its longest episode ends, so this bounds any policy's suite time;
  compaction (`pursuit-eval compact=true`, the default) stops paying for the ended episodes.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import torch

TARGET_S = 15 * 60


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--checkpoint", default=None, help="evaluate a trained checkpoint instead of APF+PN")
    parser.add_argument("--step-probe", type=int, default=50, help="steps timed for the worst-case figure")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    parser.add_argument(
        "--compare", nargs="?", const="compact", choices=("compact", "pack"), default=None,
        help="time lockstep against compacted batches (compact), or settings alone against packed (pack)",
    )
    parser.add_argument("--suite", default="main", help="suite to time (a sweep for --compare pack)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from hydra import compose, initialize_config_dir

    from pursuit.evaluation.config import register_configs, suite_settings
    from pursuit.evaluation.eval import CONF_DIR
    from pursuit.evaluation.evaluate import evaluate_suite, make_eval_env, setting_env_config
    from pursuit.evaluation.metrics import read_csv
    from pursuit.evaluation.policies import RandomPolicy, checkpoint_source, scripted_source

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        suite = compose("eval", overrides=[f"suite={args.suite}"]).suite
    source = checkpoint_source(args.checkpoint, args.device) if args.checkpoint else scripted_source("apf_pn")
    total = args.episodes * args.seeds * len(suite.sweep)
    print(
        f"device: {args.device}, torch threads: {torch.get_num_threads()}, cpus: {os.cpu_count()}, "
        f"policy: {source.method}, suite {suite.name}: {len(suite.sweep)} settings x {args.seeds} seeds x "
        f"{args.episodes} episodes"
    )

    # (label, compact, pack) per timed run, one after the other on the same episodes' seeds
    modes = {
        None: [("compacted", True, True)],
        "compact": [("lockstep", False, True), ("compacted", True, True)],
        "pack": [("one setting at a time", True, False), ("packed", True, True)],
    }[args.compare]
    timings = []
    for label, compact, pack in modes:
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            summaries = evaluate_suite(
                source, suite, out, episodes=args.episodes, seeds=args.seeds, device=args.device,
                stats={"n_boot": 200}, log=print, compact=compact, pack=pack,
            )  # fmt: skip
            suite_s = time.perf_counter() - start
            timings.append(suite_s)
            table = read_csv(f"{out}/episodes.csv")
        # A lockstep batch runs until its longest episode ends: its steps are the per-seed maxima.
        seeds = set(table["seed"].tolist())
        batched_steps = sum(int(table["steps"][table["seed"] == s].max()) for s in seeds)
        steps = float(table["steps"].mean())
        success = ", ".join(f"{v['metrics']['success']['mean']:.3f}" for v in summaries.values())
        scaled = f"; scaled to 3 x 500: {suite_s * 1500 / total:.0f} s (target {TARGET_S} s)"
        print(
            f"measured, {label}: {suite_s:.1f} s for {total} episodes = {total / suite_s:.2f} episodes/s; "
            f"mean episode {steps:.0f} steps, longest per seed {batched_steps} (incl. env builds and "
            f"outputs); success per setting {success}"
            + (scaled if suite.name == "main" else "")
        )
    if args.compare:
        print(f"{modes[1][0]} / {modes[0][0]} wall time: {timings[1] / timings[0]:.2f}")

    setting = suite_settings(suite)[0]
    env_cfg = setting_env_config(source.env_config, setting)
    env = make_eval_env(source.config, env_cfg, setting, args.episodes, device=args.device)
    policy = RandomPolicy(env.full_action_spec["agents", "action"].shape, device=args.device)
    with torch.no_grad():
        td = env.reset()
        for i in range(args.step_probe + 5):
            if i == 5:  # warm-up steps excluded
                start = time.perf_counter()
            td = env.step_mdp(env.step(policy(td)))
        step_s = (time.perf_counter() - start) / args.step_probe
    worst = step_s * int(env_cfg.max_steps) * 3 * (500 / args.episodes if args.episodes < 500 else 1)
    print(
        f"worst case: {step_s * 1e3:.1f} ms per batched step at {args.episodes} envs "
        f"({args.episodes / step_s:.0f} env-steps/s); 3 batches x {int(env_cfg.max_steps)} steps "
        f"at 500 envs = {worst:.0f} s (target {TARGET_S} s; assumes linear scaling when --episodes < 500)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
