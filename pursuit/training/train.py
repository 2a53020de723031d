"""`pursuit-train`: PPO (IPPO or MAPPO) on PursuitEnv through the curriculum, as a Hydra app.

The loop follows torchrl's multi-agent PPO recipe (``sota-implementations/multiagent/mappo_ippo.py``):
collect a batch with ``Collector``, compute the multi-agent GAE with the loss's value estimator, run
a few epochs of minibatches from a replay buffer, log, checkpoint. IPPO and MAPPO differ only in
the critic builder and the loss class, both chosen by config.

    pursuit-train                                   # OURS-LITE, wandb offline
    pursuit-train baseline=ctde_mappo logger=csv
    pursuit-train -m baseline=ours_lite,full_obs seed=0,1,2
    pursuit-train train.resume=auto                 # continue the latest run of this baseline+seed
"""

from __future__ import annotations

import os
import random
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.modules import set_recurrent_mode
from tqdm import tqdm

from pursuit.cli_args import OutputError, is_pursuit_error, os_error_line, print_error
from pursuit.config import CONF_DIR as CONF_PATH
from pursuit.config import validate
from pursuit.devices import resolve_device
from pursuit.training import checkpoint as ckpt
from pursuit.training.builders import (
    config_from_yaml,
    make_critic,
    make_env,
    make_loss,
    make_policy,
    set_stage,
    signature,
)
from pursuit.training.curriculum import Curriculum
from pursuit.training.logging_utils import (
    episode_metrics,
    exploration_metrics,
    make_logger,
    nan_action_metrics,
    reward_term_metrics,
)
from pursuit.training.lr_schedules import KLAdaptiveFactor, lr_factor
from pursuit.world.cache import remove_orphan_temp_files

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")
# Written by the shifted GAE; torchrl's losses mask the samples it marks False.
SHIFTED_VALID = "shifted_valid"
DIAGNOSTIC_KEYS = ("entropy", "kl_approx", "clip_fraction", "explained_variance", "ESS")


def train(cfg: DictConfig, output_dir: str | Path) -> dict:
    """Train one run; returns the last iteration's metrics."""
    validate(cfg)
    output_dir = Path(output_dir)
    seed_everything(cfg.seed)
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    device = resolve_device(cfg.device)
    recurrent = cfg.model.name == "gru"
    frames_per_batch = cfg.train.num_envs * cfg.train.rollout_steps
    n_iterations = max(1, cfg.train.total_frames // frames_per_batch)
    resume_path = ckpt.resolve_resume(cfg.train.resume, output_dir, cfg.baseline.name, cfg.seed)
    payload = ckpt.load_checkpoint(resume_path) if resume_path is not None else None

    # Env, curriculum, models, loss
    # Burn-in of one episode's time limit before a success promotion (see Curriculum).
    curriculum = Curriculum.from_config(cfg.train.curriculum, burn_in=cfg.env.max_steps)
    env = make_env(cfg, cfg.train.num_envs, device)
    env.set_seed(cfg.seed)
    policy = make_policy(cfg, env)
    critic = make_critic(cfg, env)
    loss_module = make_loss(cfg, policy, critic)
    optim = torch.optim.Adam(loss_module.parameters(), cfg.train.lr)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optim, lr_factor(cfg.train, n_iterations))

    # Resume
    iteration, frames = 0, 0
    if payload is not None:
        ckpt.check_compatible(payload, signature(cfg, env), resume_path)
        ckpt.resume_conflict(config_from_yaml(payload["config"]), cfg, resume_path)
        try:
            loss_module.load_state_dict(payload["loss"])
        except RuntimeError as exc:
            raise ckpt.CheckpointError(f"checkpoint {resume_path}: weights do not fit this config "
                                       f"({str(exc).splitlines()[0]})") from exc
        optim.load_state_dict(payload["optimizer"])
        scheduler.load_state_dict(payload["scheduler"])
        # The optimiser's and the schedule's saved lr would win over train.lr, and the run's config
        # would then claim an lr it does not use: this run's train.lr is the schedule's base, and the
        # current lr is that base at the restored schedule position.
        scheduler.base_lrs = [float(cfg.train.lr)] * len(optim.param_groups)
        factor = scheduler.lr_lambdas[0](scheduler.last_epoch)
        for group in optim.param_groups:
            group["initial_lr"] = float(cfg.train.lr)
            group["lr"] = float(cfg.train.lr) * factor
        scheduler._last_lr = [group["lr"] for group in optim.param_groups]
        curriculum.load_state_dict(payload["curriculum"])
        iteration, frames = payload["iteration"], payload["frames"]
        print(f"pursuit-train: resuming {resume_path} at iteration {iteration}, {frames} frames",
              file=sys.stderr)
    set_stage(env, curriculum.stage)
    if iteration >= n_iterations:
        print(f"pursuit-train: {resume_path} already holds all {n_iterations} iterations; nothing to do",
              file=sys.stderr)
        return payload["metrics"]

    collector = Collector(
        env,
        policy,
        device=device,
        storing_device=device,
        frames_per_batch=frames_per_batch,
        total_frames=max(0, n_iterations - iteration) * frames_per_batch,
        auto_register_policy_transforms=False,  # make_env adds the GRU's InitTracker and primer
        compile_policy=True if cfg.train.compile else None,
    )
    if payload is not None:
        # Building the collector reset the envs; the checkpoint's running episodes and random
        # state replace that, so the run continues exactly where the unbroken one is.
        ckpt.restore_rng_state(payload["rng"], ckpt.env_generators(env))
        if not ckpt.continue_episodes(payload.get("episodes"), env, collector):
            print(f"pursuit-train: {resume_path} holds no running episodes of {cfg.train.num_envs} "
                  f"sub-envs; starting fresh ones", file=sys.stderr)
            collector.reset()

    # Recurrent minibatches are whole [rollout_steps] chunks, so the storage holds one per sub-env.
    chunk = cfg.train.rollout_steps if recurrent else 1
    replay_buffer = ReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch // chunk, device=device),
        sampler=SamplerWithoutReplacement(),
        batch_size=cfg.train.minibatch_size // chunk,
    )
    n_minibatches = frames_per_batch // cfg.train.minibatch_size
    train_keys = train_keys_of(loss_module)
    target_kl = cfg.algorithm.target_kl

    update = make_update(loss_module, optim, cfg.train.max_grad_norm)

    if cfg.train.compile:
        # As torchrl's PPO recipes do: the whole step is one compiled function; the loss's backward
        # graph is compiled with its forward (AOTAutograd), `.backward()` is a graph break, and the
        # clipping and the Adam step after it are a second graph.
        update = torch.compile(update)

    logger = make_logger(cfg, output_dir, {"resumed_from": str(resume_path) if resume_path else None})
    checkpoint_dir = output_dir / "checkpoints"
    remove_orphan_temp_files(checkpoint_dir)  # left by a run of this folder killed mid-write
    # A time-limited run ends at its time budget long before its frame total (the default 50 M), so
    # its bar counts seconds of the budget, and the frames go in the postfix; otherwise it counts frames.
    timed = bool(cfg.train.time_limit_min)
    if timed:
        bar = tqdm(total=round(60.0 * cfg.train.time_limit_min), unit="s", dynamic_ncols=True,
                   disable=not cfg.train.progress, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} s "
                   "[{elapsed}<{remaining}{postfix}]")
    else:
        bar = tqdm(total=n_iterations * frames_per_batch, initial=frames, unit="frames", dynamic_ncols=True,
                   disable=not cfg.train.progress)
    metrics: dict = {}
    run_start = time.perf_counter()
    deadline = run_start + 60.0 * cfg.train.time_limit_min if cfg.train.time_limit_min else None
    iteration_start = time.perf_counter()
    for data in collector:
        collect_time = time.perf_counter() - iteration_start
        iteration += 1
        frames += data.numel()

        with torch.no_grad():
            # No params: the shifted single call (see make_loss) needs the same parameters at t
            # and t + 1, and without params the estimator runs the critic as it is.
            loss_module.value_estimator(data)
        replay_buffer.empty()
        # The loss reads a few keys of the ~65 a batch carries (info, the 338-D state, "next"):
        # storing only those makes every minibatch sample copy a fraction of the bytes.
        train_data = data.select(*train_keys, strict=False)
        replay_buffer.extend(train_data if recurrent else train_data.reshape(-1))

        update_start = time.perf_counter()
        training_tds = []
        with set_recurrent_mode(recurrent):
            for _ in range(cfg.train.num_epochs * n_minibatches):
                training_tds.append(update(replay_buffer.sample()))
                # algorithm.target_kl: the batch's epochs stop once a minibatch's policy has moved
                # this far from the collecting one (measured before that step). torchrl's kl_approx
                # is the k1 estimate mean(log pi_old - log pi), which a minibatch can draw below
                # zero; its magnitude is what the bound reads.
                if target_kl is not None and abs(float(training_tds[-1]["kl_approx"])) > target_kl:
                    break
        if isinstance(scheduler.lr_lambdas[0], KLAdaptiveFactor):
            scheduler.lr_lambdas[0].update(float(torch.stack([t["kl_approx"] for t in training_tds]).mean()))
        scheduler.step()
        collector.update_policy_weights_()
        update_time = time.perf_counter() - update_start

        # Curriculum and metrics; the episode/* metrics are over every episode that ended.
        episodes = episode_metrics(data)
        promoted = curriculum.record(data, (iteration - 1) * cfg.train.rollout_steps)
        if promoted:
            set_stage(env, curriculum.stage)
            minutes = (time.perf_counter() - run_start) / 60.0
            bar.write(f"pursuit-train: stage {curriculum.stage} at {frames} frames ({minutes:.1f} min), "
                      f"promoted by {curriculum.promotion_reasons[-1]}")
        iteration_time = time.perf_counter() - iteration_start
        losses = torch.stack(training_tds).float().mean()
        metrics = {
            **episodes,
            **reward_term_metrics(data),
            **nan_action_metrics(data),
            **{f"train/{k}": float(v) for k, v in losses.items()},
            "train/lr": scheduler.get_last_lr()[0],
            "train/update_fraction": len(training_tds) / (cfg.train.num_epochs * n_minibatches),
            **exploration_metrics(data, cfg.model.residual_scale),
            "curriculum/stage": curriculum.stage,
            "curriculum/recent_success": curriculum.success_rate,
            "curriculum/gate_tau": curriculum.gate_tau or 0.0,
            "time/frames_per_s": data.numel() / iteration_time,
            "time/collect_s": collect_time,
            "time/update_s": update_time,
            "time/elapsed_s": time.perf_counter() - run_start,
            "frames": frames,
            "iteration": iteration,
        }
        if logger is not None and iteration % cfg.logger.log_every == 0:
            logger.log_metrics(metrics, step=frames)
        batch_success = episodes.get("episode/success", float("nan"))
        postfix = {"stage": curriculum.stage, "success": f"{batch_success:.2f}",
                   "fps": f"{metrics['time/frames_per_s']:.0f}"}
        if timed:
            bar.update(min(round(time.perf_counter() - run_start), bar.total) - bar.n)
            postfix["frames"] = f"{frames / 1e6:.2f}M"
        else:
            bar.update(data.numel())
        bar.set_postfix(postfix)
        if metrics.get("env/nan_actions"):
            bar.write(f"pursuit-train: iteration {iteration}: {metrics['env/nan_actions']:.0f} agent-steps "
                      f"had a NaN action (read as 0); the policy has diverged")

        # Checkpoint, with the episodes in flight: a resume continues them, so none is cut.
        out_of_time = deadline is not None and time.perf_counter() >= deadline
        last = iteration >= n_iterations or out_of_time
        periodic = cfg.train.checkpoint_every > 0 and iteration % cfg.train.checkpoint_every == 0
        if periodic or last:
            ckpt.save_checkpoint(
                {
                    "iteration": iteration,
                    "frames": frames,
                    "baseline": cfg.baseline.name,
                    "seed": cfg.seed,
                    "config": OmegaConf.to_yaml(cfg, resolve=True),
                    "compat": signature(cfg, env),
                    "policy": ckpt.weights(policy),
                    "critic": ckpt.weights(critic),
                    "loss": ckpt.weights(loss_module),
                    "optimizer": optim.state_dict(),
                    "scheduler": scheduler.state_dict(),
                    "curriculum": curriculum.state_dict(),
                    "rng": ckpt.rng_state(ckpt.env_generators(env)),
                    "episodes": ckpt.running_episodes(env, collector),
                    "metrics": metrics,
                },
                checkpoint_dir,
                iteration,
                keep=cfg.train.keep_checkpoints,
                periodic=periodic,
            )
        if out_of_time:
            print(f"pursuit-train: time limit of {cfg.train.time_limit_min} min reached at {frames} frames",
                  file=sys.stderr)
            break
        iteration_start = time.perf_counter()

    bar.close()
    collector.shutdown()
    if logger is not None:
        logger.close()
    return metrics


def make_update(loss_module, optim, max_grad_norm: float | None):
    """One PPO step on a minibatch, returning its losses and diagnostics, detached.

    Actor and critic gradients are clipped apart, each to ``max_grad_norm``: under one clip over
    both the actor's larger gradients also scaled the critic's down 4-5x (docs/training.md,
    "Gradient clipping"). ``grad_norm`` and ``critic_grad_norm`` are the norms before clipping."""
    actor_params = list(loss_module.actor_network_params.values(True, True))
    critic_params = list(loss_module.critic_network_params.values(True, True))
    max_norm = max_grad_norm or float("inf")

    def update(minibatch):
        loss_vals = loss_module(minibatch)
        loss_value = sum(loss_vals[key] for key in LOSS_KEYS)
        loss_value.backward()
        actor_norm = torch.nn.utils.clip_grad_norm_(actor_params, max_norm)
        critic_norm = torch.nn.utils.clip_grad_norm_(critic_params, max_norm)
        optim.step()
        optim.zero_grad()
        diagnostics = loss_vals.select(*LOSS_KEYS, *DIAGNOSTIC_KEYS, strict=False).detach()
        return diagnostics.update({"grad_norm": actor_norm, "critic_grad_norm": critic_norm})

    return update


def train_keys_of(loss_module) -> list:
    """The batch entries the PPO epochs read: the loss's inputs at time t, GAE's outputs, and the
    shifted GAE's validity mask."""
    keys = loss_module.tensor_keys
    train_keys = [k for k in loss_module.in_keys if not (isinstance(k, tuple) and k[0] == "next")]
    return train_keys + [keys.advantage, keys.value_target, keys.value, SHIFTED_VALID]


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


# An absolute path: Hydra resolves a relative one against the package (`pkg://`), and conf/ lives
# beside the package, not inside it.
CONF_DIR = str(CONF_PATH)  # Hydra takes a str; pursuit.config.CONF_DIR is the one definition


@hydra.main(version_base=None, config_path=CONF_DIR, config_name="config")
def _hydra_main(cfg: DictConfig) -> float:
    try:
        metrics = train(cfg, HydraConfig.get().runtime.output_dir)
    except Exception as exc:
        # Exit here rather than let Hydra report a failed job: it would add its own line first.
        if is_bad_input(exc):
            exit_with(exc)
        if isinstance(exc, OSError):
            exit_with(OutputError(os_error_line(exc)))
        raise
    return float(metrics.get("episode/success", float("nan")))


def is_bad_input(exc: BaseException) -> bool:
    """Config and checkpoint problems (Hydra, omegaconf, or a pursuit ValueError subclass); a
    library's own ValueError is a bug to see in full."""
    if isinstance(exc, (HydraException, OmegaConfBaseException)):
        return True
    return is_pursuit_error(exc)


def exit_with(exc: BaseException) -> None:
    """Print the error on one line (the CLIs' one error path) and exit with code 2."""
    sys.exit(print_error("pursuit-train: error", exc))


def main() -> None:
    # With full errors on, Hydra re-raises composition errors (a typo'd key, an unknown
    # baseline) instead of printing several lines and exiting 1; they become one line here.
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        _hydra_main()
    except Exception as exc:
        if is_bad_input(exc):
            exit_with(exc)
        if isinstance(exc, OSError):  # Hydra's own output folder, before the job runs
            exit_with(OutputError(os_error_line(exc)))
        raise


if __name__ == "__main__":
    main()
