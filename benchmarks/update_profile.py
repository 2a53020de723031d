"""Where the PPO update's time goes, and what the loss's `functional` mode costs, at pursuit-train's defaults.

    .venv/bin/python benchmarks/update_profile.py [--baseline ours_lite] [--rounds 3] [--minibatches 32]

Builds the default run's env, policy, critic and loss and collects one batch with its GAE
(`pursuit.training.builders.one_collected_batch`, as `pursuit-train` does), then times minibatch
steps (loss forward, backward, clipping, Adam) in two variants, alternating rounds in one process:

- `functional=True`: torchrl's default, what `pursuit-train` runs; the loss keeps the actor's and
  critic's parameters as `TensorDictParams` and swaps them into the modules on every call;
- `functional=False`: the modules keep their own parameters (no swap).

`--compare optim` times the optimiser side instead, all with `functional=True`: torch's CPU
defaults (Adam and `clip_grad_norm_` loop over the parameters one tensor at a time, since their
`foreach` kernels default on only for GPUs), Adam `foreach=True`, Adam `fused=True`, and Adam
`foreach=True` with `clip_grad_norm_(foreach=True)`.

`--compare tanh` times the networks' tanh: `torch.tanh` (`model.fast_tanh=false`) against
`2 * sigmoid(2x) - 1` (`model.fast_tanh=true`, the default since 2026-12-24).

`--compare gather` times the minibatch read: torchrl's `LazyTensorStorage` (each leaf `x[index]`,
torch's advanced indexing) against `pursuit.training.row_storage.RowGatherStorage` (`index_select`
rows, what `pursuit-train` runs since 2026-12-24; the other comparisons use it too).

Then prints torch.profiler's top operators of the default variant, by self CPU time. No target:
the figures tell which change of issue 16's list would pay.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement

from pursuit.training.builders import one_collected_batch
from pursuit.training.row_storage import RowGatherStorage
from pursuit.training.train import CONF_DIR, LOSS_KEYS, train_keys_of

# name -> (loss functional, Adam keywords, clip_grad_norm_ foreach, config overrides[, storage class])
VARIANTS = {
    "functional": {"functional=True": (True, {}, None, []), "functional=False": (False, {}, None, [])},
    "optim": {"defaults": (True, {}, None, []), "adam foreach": (True, {"foreach": True}, None, []),
              "adam fused": (True, {"fused": True}, None, []),
              "adam+clip foreach": (True, {"foreach": True}, True, [])},
    "tanh": {"torch.tanh": (True, {}, None, ["model.fast_tanh=false"]),
             "fast tanh": (True, {}, None, ["model.fast_tanh=true"])},
    "gather": {"x[index]": (True, {}, None, [], LazyTensorStorage),
               "index_select": (True, {}, None, [], RowGatherStorage)},
}


def minibatch_step_s(loss, optim, buffer, n: int, max_grad_norm: float, clip_foreach=None) -> float:
    start = time.perf_counter()
    for _ in range(n):
        vals = loss(buffer.sample())
        sum(vals[k] for k in LOSS_KEYS).backward()
        torch.nn.utils.clip_grad_norm_(loss.parameters(), max_grad_norm, foreach=clip_foreach)
        optim.step()
        optim.zero_grad()
    return (time.perf_counter() - start) / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default="ours_lite")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--minibatches", type=int, default=32, help="timed minibatch steps per round")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--compare", choices=sorted(VARIANTS), default="functional",
                        help="what the timed variants differ in (module docstring)")
    parser.add_argument("overrides", nargs="*", help="pursuit-train overrides, e.g. train.num_envs=64")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=[f"baseline={args.baseline}", "logger=none", *args.overrides])
    frames = cfg.train.num_envs * cfg.train.rollout_steps
    variants = {}
    for name, (functional, adam, clip_foreach, overrides, *storage) in VARIANTS[args.compare].items():
        _, _, loss, data = one_collected_batch(OmegaConf.merge(cfg, OmegaConf.from_dotlist(overrides)),
                                               functional)
        storage_class = storage[0] if storage else RowGatherStorage
        buffer = ReplayBuffer(storage=storage_class(frames), sampler=SamplerWithoutReplacement(),
                              batch_size=cfg.train.minibatch_size)
        buffer.extend(data.select(*train_keys_of(loss), strict=False).reshape(-1))
        optim = torch.optim.Adam(loss.parameters(), cfg.train.lr, **adam)
        minibatch_step_s(loss, optim, buffer, 2, cfg.train.max_grad_norm, clip_foreach)  # warm-up
        variants[name] = (loss, optim, buffer, clip_foreach)
    threads = torch.get_num_threads()
    print(f"{args.baseline}: minibatch {cfg.train.minibatch_size} frames, {threads} thread(s)", flush=True)
    times = {name: [] for name in variants}
    for r in range(args.rounds):
        for name, (loss, optim, buffer, clip_foreach) in variants.items():
            step_s = minibatch_step_s(loss, optim, buffer, args.minibatches, cfg.train.max_grad_norm,
                                      clip_foreach)
            times[name].append(step_s)
            print(f"round {r + 1}: {name}: {times[name][-1] * 1e3:.1f} ms per minibatch step", flush=True)
    base_name, *others = variants
    base = statistics.median(times[base_name])
    for name in others:
        print(f"{name} / {base_name}, median: {statistics.median(times[name]) / base:.2f}")

    loss, optim, buffer, _ = variants[base_name]
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        minibatch_step_s(loss, optim, buffer, 8, cfg.train.max_grad_norm)
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))


if __name__ == "__main__":
    main()
