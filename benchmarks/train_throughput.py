"""Training throughput: pursuit's full loop next to torchrl's multi-agent PPO recipe on VMAS, like for like.

    .venv/bin/python benchmarks/train_throughput.py [--iterations 3] [--rounds 3] [--threads 1] [--compile]
        [overrides of ours ...]   # e.g. model.fast_tanh=false: torch.tanh, as before 2026-12-24

Ours: `pursuit.training.train.train` (collect with PursuitEnv + transforms, multi-agent GAE, PPO epochs,
logging, curriculum) at the given batch settings. Reference: the loop of torchrl's
`sota-implementations/multiagent/mappo_ippo.py` on VMAS `simple_tag` with 4 adversaries (the
trained group; the single prey holds still), with the same sub-envs, rollout steps, epochs,
minibatch and network size. Frames are env steps of the whole batch in both. The first iteration
of each is warm-up and is not counted (with ``--compile`` it holds the compilation).

Two pairs, like for like, each timed in alternating rounds in one process: our IPPO baseline
(``--ippo-baseline``, default ours_lite) against the recipe's IPPO flavour (``centralised=False``,
``IPPOLoss``, a per-agent critic), and our MAPPO baseline (``--mappo-baseline``, ctde_mappo: one
critic pass per frame over the state) against the recipe's MAPPO (its centralised critic). Target:
both median ratios >= 1.0 at the defaults, one thread (the throughput issue asks 1.5); <= 4 GiB
resident. Also printed: the matrix products of one minibatch step of each loop (GFLOP, forward
and backward, torch.profiler's count), since the update runs them near the core's peak
(benchmarks/update_limit.py) and how much more of them ours does bounds the ratio. Needs the `bench` extra
(vmas).
"""

from __future__ import annotations

import argparse
import csv
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import IPPOLoss, MAPPOLoss, ValueEstimators

from pursuit.training.train import CONF_DIR, train


def step_gflop(loss_module, minibatch) -> float:
    """GFLOP of the matrix products of one PPO minibatch step, forward and backward, as
    torch.profiler counts them (``with_flops``: mm, addmm, bmm): the arithmetic a loop cannot do
    without. (torch's FlopCounterMode would be the direct tool, but its module tracker tests
    tensordict modules for truth, which tensordict refuses.)"""
    torch.manual_seed(0)
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU], with_flops=True) as prof:
        vals = loss_module(minibatch)
        (vals["loss_objective"] + vals["loss_critic"] + vals["loss_entropy"]).backward()
    loss_module.zero_grad()
    return sum(e.flops for e in prof.events() if e.name in ("aten::mm", "aten::addmm", "aten::bmm")) / 1e9


def ours_gflop(args, baseline: str) -> float:
    """``step_gflop`` of our loop's loss on a minibatch of one batch collected as pursuit-train does."""
    from pursuit.training.builders import one_collected_batch

    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=our_overrides(args, baseline))
    _, _, loss, data = one_collected_batch(cfg)
    return step_gflop(loss, data.reshape(-1)[: args.minibatch])


def our_overrides(args, baseline: str) -> list[str]:
    frames_per_batch = args.num_envs * args.rollout_steps
    return [
        f"baseline={baseline}", f"train.compile={args.compile}", "logger=csv", f"device={args.device}",
        f"env.map={args.map}",
        f"train.num_envs={args.num_envs}", f"train.rollout_steps={args.rollout_steps}",
        f"train.num_epochs={args.epochs}", f"train.minibatch_size={args.minibatch}",
        f"train.total_frames={(args.iterations + 1) * frames_per_batch}", "train.checkpoint_every=0",
        "train.progress=false", f"train.threads={args.threads}",
        f"model.actor_cells=[{args.cells},{args.cells}]", f"model.critic_cells=[{args.cells},{args.cells}]",
        "train.curriculum.start_stage=1", "train.curriculum.final_stage=1", *args.overrides,
    ]


def ours(args, baseline: str) -> float:
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        cfg = compose("config", overrides=our_overrides(args, baseline))
    with tempfile.TemporaryDirectory() as out:
        train(cfg, out)
        scalars = next(Path(out).glob("csv/*/scalars"))
        column = {}
        for name in ("frames_per_s", "collect_s", "update_s"):
            rows = (scalars / f"time/{name}.csv").read_text().splitlines()
            column[name] = [float(r[1]) for r in csv.reader(rows)][1:]
    rates = column["frames_per_s"]
    split = {k: sum(column[k]) / len(column[k]) for k in ("collect_s", "update_s")}
    return len(rates) / sum(1.0 / r for r in rates), split  # frames-weighted mean: equal frames per batch


def reference(args, centralised: bool = True) -> float:
    """torchrl's multi-agent PPO recipe on VMAS simple_tag (4 adversaries): MAPPO (centralised
    critic, the target's reference) or, with ``centralised=False``, the recipe's IPPO flavour."""
    from torchrl.envs.libs.vmas import VmasEnv

    from pursuit.extras import require_extra

    require_extra("vmas", "bench", "the VMAS reference of this benchmark")

    torch.manual_seed(0)
    group = "adversary"
    env = VmasEnv(scenario="simple_tag", num_envs=args.num_envs, continuous_actions=True, max_steps=100,
                  device=args.device, seed=0, num_adversaries=4, num_good_agents=1)
    obs_dim = env.observation_spec[group, "observation"].shape[-1]
    n_agents, act_dim = env.action_spec[group, "action"].shape[-2:]
    cells = [args.cells, args.cells]
    actor_net = nn.Sequential(
        MultiAgentMLP(obs_dim, 2 * act_dim, n_agents, centralized=False, share_params=True, num_cells=cells,
                      activation_class=nn.Tanh, device=args.device),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=[(group, "observation")],
                         out_keys=[(group, "loc"), (group, "scale")]),
        spec=env.full_action_spec_unbatched[group, "action"], in_keys=[(group, "loc"), (group, "scale")],
        out_keys=[(group, "action")], distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True,
    )
    prey = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 2, device=obs.device),
                            in_keys=[("agent", "observation")], out_keys=[("agent", "action")])
    critic = TensorDictModule(
        MultiAgentMLP(obs_dim, 1, n_agents, centralized=centralised, share_params=True, num_cells=cells,
                      activation_class=nn.Tanh, device=args.device),
        in_keys=[(group, "observation")], out_keys=[(group, "state_value")],
    )
    frames_per_batch = args.num_envs * args.rollout_steps
    collector = Collector(env, TensorDictSequential(actor, prey), frames_per_batch=frames_per_batch,
                          total_frames=(args.iterations + 1) * frames_per_batch, device=args.device,
                          auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch, device=args.device),
                          sampler=SamplerWithoutReplacement(), batch_size=args.minibatch)
    loss_class = MAPPOLoss if centralised else IPPOLoss
    loss_module = loss_class(actor, critic, clip_epsilon=0.2, entropy_coeff=0.01)
    loss_module.set_keys(reward=(group, "reward"), action=(group, "action"),
                         sample_log_prob=(group, "action_log_prob"), value=(group, "state_value"))
    loss_module.make_value_estimator(ValueEstimators.MAGAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss_module.parameters(), 3e-4)
    rates, collect_s, update_s = [], [], []
    start = time.perf_counter()
    for data in collector:
        collected = time.perf_counter()
        with torch.no_grad():
            loss_module.value_estimator(data, params=loss_module.critic_network_params,
                                        target_params=loss_module.target_critic_network_params)
        buffer.empty()
        buffer.extend(data.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(frames_per_batch // args.minibatch):
                vals = loss_module(buffer.sample())
                (vals["loss_objective"] + vals["loss_critic"] + vals["loss_entropy"]).backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 1.0)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        now = time.perf_counter()
        rates.append(data.numel() / (now - start))
        collect_s.append(collected - start)
        update_s.append(now - collected)
        start = now
    collector.shutdown()
    rates = rates[1:]
    split = {"collect_s": sum(collect_s[1:]) / len(rates), "update_s": sum(update_s[1:]) / len(rates),
             "gflop": step_gflop(loss_module, buffer.sample())}  # after the timing
    return len(rates) / sum(1.0 / r for r in rates), split


def main() -> None:
    with initialize_config_dir(config_dir=CONF_DIR, version_base=None):
        defaults = compose("config")  # the default batch settings of pursuit-train
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=defaults.train.num_envs)
    parser.add_argument("--rollout-steps", type=int, default=defaults.train.rollout_steps)
    parser.add_argument("--epochs", type=int, default=defaults.train.num_epochs)
    parser.add_argument("--minibatch", type=int, default=defaults.train.minibatch_size)
    parser.add_argument("--cells", type=int, default=defaults.model.actor_cells[0], help="hidden width")
    parser.add_argument("--iterations", type=int, default=3, help="timed iterations after one warm-up")
    parser.add_argument("--map", default="stage5")
    parser.add_argument("--ippo-baseline", default="ours_lite", help="our IPPO baseline of the first pair")
    parser.add_argument("--mappo-baseline", default="ctde_mappo", help="our MAPPO baseline, second pair")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=defaults.train.threads)
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of the four loops")
    parser.add_argument("--compile", action="store_true", help="train.compile=true for ours")
    parser.add_argument("overrides", nargs="*",
                        help="pursuit-train overrides for ours, e.g. model.fast_tanh=false (torch.tanh)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"settings: {args.num_envs} sub-envs x {args.rollout_steps} steps = "
          f"{args.num_envs * args.rollout_steps} frames/batch, {args.epochs} epochs, "
          f"minibatch {args.minibatch}, "
          f"{args.cells}x2 MLPs, device {args.device}, {args.threads} thread(s); ours with "
          f"{args.overrides or 'the defaults'}", flush=True)
    # Rounds alternate the loops, so a change in the machine's load hits them alike; the summary
    # is each round's ratio and their median.
    pairs = [
        ("the recipe, IPPO flavour (per-agent critic)", lambda: reference(args, centralised=False),
         f"pursuit-train {args.ippo_baseline}", lambda: ours(args, args.ippo_baseline)),
        ("the recipe, MAPPO (centralised critic)", lambda: reference(args),
         f"pursuit-train {args.mappo_baseline}", lambda: ours(args, args.mappo_baseline)),
    ]
    loops = {name: loop for ref_name, ref, our_name, our in pairs
             for name, loop in ((ref_name, ref), (our_name, our))}
    rates = {name: [] for name in loops}
    recipe_gflop = {}
    for r in range(args.rounds):
        for name, loop in loops.items():
            torch.set_num_threads(args.threads)
            rate, split = loop()
            rates[name].append(rate)
            if "gflop" in split:
                recipe_gflop[name] = split["gflop"]
            print(f"round {r + 1}: {name}: {rate:8.0f} frames/s  (collect {split['collect_s']:.2f} s + "
                  f"update {split['update_s']:.2f} s per batch)", flush=True)
    # The arithmetic each loop cannot avoid: how much more of it ours does bounds the ratio when
    # both updates run their products near the core's peak (benchmarks/update_limit.py).
    gflop = {f"pursuit-train {b}": ours_gflop(args, b) for b in (args.ippo_baseline, args.mappo_baseline)}
    for ref_name, _, our_name, _ in pairs:
        print(f"matrix products per minibatch step, forward and backward: {our_name} {gflop[our_name]:.3f} "
              f"GFLOP, {ref_name} {recipe_gflop[ref_name]:.3f} GFLOP "
              f"({gflop[our_name] / recipe_gflop[ref_name]:.2f}x)")
    for ref_name, _, our_name, _ in pairs:
        ratios = [m / f for m, f in zip(rates[our_name], rates[ref_name])]
        print(f"ratio {our_name} / {ref_name}: {' / '.join(f'{x:.2f}' for x in ratios)}, "
              f"median of {len(ratios)} round(s) {statistics.median(ratios):.2f}  (SPEC target >= 1.0; "
              f"the throughput issue's >= 1.5)")
    rss_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"peak resident memory of this process: {rss_gib:.2f} GiB  (target <= 4 GiB)")
    sys.stdout.flush()


if __name__ == "__main__":
    from pursuit.extras import MissingExtraError

    try:
        main()
    except MissingExtraError as err:
        raise SystemExit(f"{__file__}: {err}") from None
