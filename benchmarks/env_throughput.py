"""Environment throughput: PursuitEnv (Stage 5) against VMAS simple_tag (4 adversaries + 1 agent).

Both run in this process on the same device with random actions in [-1, 1] through torchrl's
``step_and_maybe_reset`` (PursuitEnv auto-resets finished sub-envs; VMAS simple_tag never ends),
alternating over a few rounds and keeping each env's best round.
Prints env-steps/s of both, their ratio (SPEC §10 target: >= 1.0 at 256 and 4,096 sub-envs on the
CPU), and the per-step time split of PursuitEnv.

    python benchmarks/env_throughput.py                      # 256 and 4096 on the CPU
    python benchmarks/env_throughput.py --device cuda --num-envs 65536 --no-vmas
"""

from __future__ import annotations

import argparse
import sys
import time

import torch


def _sync(device):
    if torch.device(device).type == "cuda":
        torch.cuda.synchronize()


def _random_actions(env, td, device):
    for key in env.action_keys:
        spec = env.full_action_spec[key]
        low, high = spec.space.low, spec.space.high
        td.set(key, low + (high - low) * torch.rand(spec.shape, device=device))
    return td


def _time_env(env, steps: int, warmup: int, device) -> float:
    """Env-steps per second over ``steps`` batched steps."""
    td = env.reset()
    for _ in range(warmup):
        _, td = env.step_and_maybe_reset(_random_actions(env, td, device))
    _sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        _, td = env.step_and_maybe_reset(_random_actions(env, td, device))
    _sync(device)
    return env.batch_size[0] * steps / (time.perf_counter() - start)


def _phase_split(env, steps: int, device) -> tuple[dict, float]:
    from pursuit.env.phase_timer import PhaseTimer

    env.game.timer = PhaseTimer(device)
    td = env.reset()
    _sync(device)
    start = time.perf_counter()
    for _ in range(steps):
        _, td = env.step_and_maybe_reset(_random_actions(env, td, device))
    _sync(device)
    total = (time.perf_counter() - start) / steps
    env.game.timer, totals = None, env.game.timer.totals
    return {k: v / steps for k, v in totals.items()}, total


def _vmas(num_envs: int, device):
    from torchrl.envs.libs.vmas import VmasEnv

    from pursuit.extras import require_extra

    require_extra("vmas", "bench", "the VMAS reference of this benchmark")

    return VmasEnv(
        "simple_tag",
        num_envs=num_envs,
        continuous_actions=True,
        max_steps=None,
        device=device,
        num_adversaries=4,
        num_good_agents=1,
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[256, 4096])
    parser.add_argument("--steps", type=int, default=40, help="timed steps per measurement")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3, help="alternating timing rounds; the best counts")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads; 0 keeps torch's default. Default 1: on a busy 2-core machine "
        "OpenMP threads spin against other processes and every small op pays for it",
    )
    parser.add_argument("--no-vmas", action="store_true", help="skip VMAS (e.g. where it is not installed)")
    parser.add_argument("--map", default="stage5")
    parser.add_argument("--sensing-cost", action="store_true",
                        help="also time the obstacle-only LiDAR (env.lidar_sees_pursuers=false) in the "
                             "same rounds and print what sensing the teammates costs")
    args = parser.parse_args(argv)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    from pursuit.env import PursuitEnv
    from pursuit.env.state import state_bytes_per_env

    device = torch.device(args.device)
    print(
        f"device {device}, torch threads {torch.get_num_threads()}, {args.steps} timed steps, map {args.map}"
    )
    print("note: on a shared machine these figures are pessimistic; the ratio is what counts")
    rows = []
    for num_envs in args.num_envs:
        env = PursuitEnv({"map": args.map}, num_envs=num_envs, device=device)
        env.set_seed(0)
        vmas_env = None
        if not args.no_vmas:
            try:
                vmas_env = _vmas(num_envs, device)
            except ImportError:
                print("vmas is not installed: pip install -e '.[bench]'", file=sys.stderr)
                return 2
            vmas_env.set_seed(0)
        # Alternate the two envs over a few rounds and keep each one's best round, so that a burst
        # of load from other processes penalises neither side alone.
        blind = None
        if args.sensing_cost:
            blind = PursuitEnv({"map": args.map, "lidar_sees_pursuers": False}, num_envs=num_envs,
                               device=device)
            blind.set_seed(0)
        ours = theirs = without = 0.0
        for _ in range(args.rounds):
            ours = max(ours, _time_env(env, args.steps, args.warmup, device))
            if vmas_env is not None:
                theirs = max(theirs, _time_env(vmas_env, args.steps, args.warmup, device))
            if blind is not None:
                without = max(without, _time_env(blind, args.steps, args.warmup, device))
        theirs = theirs or None
        split, step_s = _phase_split(env, max(args.steps // 2, 5), device)
        state_bytes = state_bytes_per_env(env.state)
        del env, vmas_env
        rows.append((num_envs, ours, theirs))
        if blind is not None:
            print(f"\nnum_envs {num_envs:>6}: obstacle-only LiDAR {without:12,.0f} env-steps/s; sensing the "
                  f"teammates costs {1 - ours / without:.1%} of it"
                  + (f" (ratio to VMAS without it {without / theirs:.2f})" if theirs else ""))
            del blind
        ratio = f"{ours / theirs:6.2f}" if theirs else "   n/a"
        vm = f"{theirs:12,.0f}" if theirs else "         n/a"
        print(
            f"\nnum_envs {num_envs:>6}: PursuitEnv {ours:12,.0f} env-steps/s | VMAS simple_tag {vm} | "
            f"ratio {ratio} (target >= 1.0) | state {state_bytes} B/env (budget 16384)"
        )
        other = step_s - sum(split.values())
        parts = [f"{k} {v * 1e3:.2f} ms ({v / step_s:.0%})" for k, v in split.items()]
        print(
            f"  step {step_s * 1e3:.2f} ms: "
            + ", ".join(parts)
            + f", torchrl+resets+glue {other * 1e3:.2f} ms "
            f"({other / step_s:.0%})"
        )
    if device.type == "cuda" and rows:
        best = max(r[1] for r in rows)
        print(f"\nGPU target (SPEC §10): >= 5,000,000 env-steps/s at 65,536 sub-envs; best here {best:,.0f}")
    return 0


if __name__ == "__main__":
    from pursuit.extras import MissingExtraError

    try:
        raise SystemExit(main())
    except MissingExtraError as err:
        raise SystemExit(f"{__file__}: {err}") from None
