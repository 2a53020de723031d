"""The PPO update against this core's arithmetic limit: the same matrix products and tanh alone.

    .venv/bin/python benchmarks/update_limit.py [--baseline ours_lite] [--rounds 3] [--threads 1]
        [--dtypes float32,bfloat16] [overrides...]   # e.g. model=gru, the preset's actor

Builds a run's env, policy, critic and loss as `pursuit-train` does (`pursuit.training.builders`),
collects one batch with its GAE (`one_collected_batch`), and times the minibatch step
`pursuit-train` runs (`pursuit.training.train.make_update`: loss forward, backward, the two
gradient clips, Adam), with recurrent chunks for a GRU actor as the training loop samples them.

The limit: torch.profiler records the step's matrix products and tanh ops with their input
shapes (`aten::mm`, `aten::addmm`, `aten::bmm`, `aten::tanh`, `aten::tanh_backward`, whatever
autograd and the GRU call underneath); each shape is then run alone on fresh tensors, as many
times as the step calls it, in each `--dtypes` (bfloat16 runs everywhere, but only a CPU with
native bf16 instructions, `torch.backends.cpu.get_cpu_capability()` AVX512 with bf16 or AMX,
runs it faster than float32). Printed: the step's time, the same ops alone, and the fraction of
the step those ops would take at that speed (the target of the throughput issue: >= 30 %), and
the products' GFLOP/s in the step against alone. Rounds alternate the step and the ops in one
process. No assertion: the figures go to benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import Counter

import torch
from hydra import compose, initialize_config_dir
from torchrl.data import ReplayBuffer, SamplerWithoutReplacement
from torchrl.modules import set_recurrent_mode

from pursuit.training.builders import one_collected_batch
from pursuit.training.row_storage import RowGatherStorage
from pursuit.training.train import CONF_DIR, make_update, train_keys_of

OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::tanh", "aten::tanh_backward")


def build_step(cfg):
    """The minibatch step of pursuit-train on one collected batch, and its replay buffer."""
    _, _, loss, data = one_collected_batch(cfg)
    frames = cfg.train.num_envs * cfg.train.rollout_steps
    recurrent = cfg.model.name == "gru"
    chunk = cfg.train.rollout_steps if recurrent else 1
    buffer = ReplayBuffer(storage=RowGatherStorage(frames // chunk), sampler=SamplerWithoutReplacement(),
                          batch_size=cfg.train.minibatch_size // chunk)
    selected = data.select(*train_keys_of(loss), strict=False)
    buffer.extend(selected if recurrent else selected.reshape(-1))
    optim = torch.optim.Adam(loss.parameters(), cfg.train.lr)
    update = make_update(loss, optim, cfg.train.max_grad_norm)

    def steps(n: int) -> float:
        start = time.perf_counter()
        with set_recurrent_mode(recurrent):
            for _ in range(n):
                update(buffer.sample())
        return (time.perf_counter() - start) / n

    return steps


def recorded_ops(steps) -> Counter:
    """(op, input shapes) -> calls per minibatch step, for the ops of ``OPS``."""
    n = 4
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU], record_shapes=True) as prof:
        steps(n)
    calls = Counter()
    for event in prof.events():
        if event.name in OPS:
            shapes = tuple(tuple(s) for s in event.input_shapes if isinstance(s, (list, tuple)))
            calls[(event.name, shapes)] += 1
    return Counter({key: count / n for key, count in calls.items()})


def op_call(name: str, shapes: tuple, dtype: torch.dtype):
    """A closure running one op of the step on fresh tensors of its shapes, and its FLOPs."""
    t = [torch.randn(s, dtype=dtype) if len(s) else None for s in shapes]
    if name == "aten::mm":
        (m, k), (_, n) = shapes[0], shapes[1]
        return (lambda: torch.mm(t[0], t[1])), 2 * m * k * n
    if name == "aten::addmm":
        (m, k), (_, n) = shapes[1], shapes[2]
        return (lambda: torch.addmm(t[0], t[1], t[2])), 2 * m * k * n
    if name == "aten::bmm":
        (b, m, k), (_, _, n) = shapes[0], shapes[1]
        return (lambda: torch.bmm(t[0], t[1])), 2 * b * m * k * n
    if name == "aten::tanh":
        return (lambda: torch.tanh(t[0])), 0
    return (lambda: torch.ops.aten.tanh_backward(t[0], t[1])), 0


def ops_alone_s(calls: Counter, dtype: torch.dtype, repeats: int) -> tuple[float, float]:
    """Seconds per minibatch step the recorded ops take alone, and the products' FLOPs."""
    total, flops = 0.0, 0.0
    for (name, shapes), count in calls.items():
        fn, op_flops = op_call(name, shapes, dtype)
        fn()  # warm-up
        reps = max(1, round(count * repeats))
        start = time.perf_counter()
        for _ in range(reps):
            fn()
        total += (time.perf_counter() - start) / reps * count
        flops += op_flops * count
    return total, flops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="ours_lite")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--minibatches", type=int, default=16, help="timed minibatch steps per round")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--dtypes", default="float32,bfloat16", help="comma-separated")
    parser.add_argument("overrides", nargs="*", help="pursuit-train overrides, e.g. model=gru")
    args = parser.parse_args()
    args.dtypes = args.dtypes.split(",")
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=[f"baseline={args.baseline}", "logger=none", *args.overrides])
    steps = build_step(cfg)
    steps(2)  # warm-up
    calls = recorded_ops(steps)
    products = {k: v for k, v in calls.items() if k[0] in OPS[:3]}
    print(f"{args.baseline} ({cfg.model.name}): minibatch {cfg.train.minibatch_size} frames, "
          f"{torch.get_num_threads()} thread(s), CPU capability {torch.backends.cpu.get_cpu_capability()}; "
          f"{sum(calls.values()):.0f} recorded ops per step ({sum(products.values()):.0f} products, "
          f"{len(products)} shapes)", flush=True)
    step_t, alone_t = [], {d: [] for d in args.dtypes}
    flops = 0.0
    for r in range(args.rounds):
        step_t.append(steps(args.minibatches))
        line = f"round {r + 1}: step {step_t[-1] * 1e3:.1f} ms"
        for d in args.dtypes:
            seconds, flops = ops_alone_s(calls, getattr(torch, d), args.minibatches)
            alone_t[d].append(seconds)
            line += f"; its products and tanh alone, {d}: {seconds * 1e3:.1f} ms"
        print(line, flush=True)
    step = statistics.median(step_t)
    print(f"products: {flops / 1e9:.3f} GFLOP per step, {flops / step / 1e9:.1f} GFLOP/s in the step")
    for d in args.dtypes:
        alone = statistics.median(alone_t[d])
        print(f"{d}: alone {alone * 1e3:.1f} ms ({flops / alone / 1e9:.1f} GFLOP/s with the tanh); "
              f"the step runs at {alone / step:.0%} of this limit")


if __name__ == "__main__":
    main()
