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

import json
import math
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig
from torchrl.modules import set_recurrent_mode

from pursuit.config import CONF_DIR as CONF_PATH
from pursuit.config.checks import validate
from pursuit.devices import autocast, resolve_update_dtype
from pursuit.errors import PursuitError
from pursuit.extras import MissingExtraError
from pursuit.front_door import run_hydra
from pursuit.training import checkpoint as ckpt
from pursuit.training.builders import build_run, make_collector, make_replay_buffer, set_stage
from pursuit.training.chase_starts import set_chase_starts
from pursuit.training.logging_utils import Progress, batch_metrics, make_logger
from pursuit.training.lr_schedules import current_lr, step_schedule
from pursuit.training.models import ResidualCommand
from pursuit.training.run_checks import check_arguments, check_run, interrupted_line, stopped_line
from pursuit.training.run_log import append_line
from pursuit.world.cache import remove_orphan_temp_files

LOSS_KEYS = ("loss_objective", "loss_critic", "loss_entropy")
# Written by the shifted GAE; torchrl's losses mask the samples it marks False.
SHIFTED_VALID = "shifted_valid"
DIAGNOSTIC_KEYS = ("entropy", "kl_approx", "clip_fraction", "explained_variance", "ESS")


def train(cfg: DictConfig, output_dir: str | Path) -> dict:
    """Train one run; returns the last iteration's metrics."""
    validate(cfg)
    seed_everything(cfg.seed)
    run = build_run(cfg, output_dir)  # env, policy, critic, loss, Adam, lr schedule, curriculum
    env, policy, loss_module, curriculum = run.env, run.policy, run.loss_module, run.curriculum
    if run.payload is not None:
        ckpt.resume(run)
        say(f"resuming {run.resume_path} at iteration {run.iteration}, {run.frames} frames", run.output_dir)
    set_stage(env, curriculum.stage)
    set_chase_starts(env, cfg, curriculum.stage, run.device)  # train.chase_starts: a pool per stage
    set_exploration_std(policy, cfg.model, run.frames, cfg.train.total_frames)
    if run.finished:
        say(f"{run.resume_path} already holds all {run.n_iterations} iterations; nothing to do",
            run.output_dir)
        return run.payload["metrics"]
    collector = run.collector = make_collector(run)
    if run.payload is not None and not ckpt.continue_run(run):
        say(f"{run.resume_path} holds no running episodes of {cfg.train.num_envs} sub-envs; "
            "starting fresh ones", run.output_dir)
    replay_buffer = make_replay_buffer(run)
    train_keys = train_keys_of(loss_module)
    update, critic_update = make_updates(run)
    resumed_from = str(run.resume_path) if run.resume_path else None
    logger = make_logger(cfg, run.output_dir, {"resumed_from": resumed_from})
    remove_orphan_temp_files(run.checkpoint_dir)  # left by a run of this folder killed mid-write
    run_start = iteration_start = time.perf_counter()
    deadline = run_start + 60.0 * cfg.train.time_limit_min if cfg.train.time_limit_min else None
    progress = Progress(cfg.train, run.n_iterations * run.frames_per_batch, run.frames, run_start,
                        run.output_dir, deadline)
    metrics: dict = {}
    for data in collector:
        times = {"collect": time.perf_counter() - iteration_start}
        run.iteration += 1
        run.frames += data.numel()
        with torch.no_grad():  # GAE; no params: the shifted single call needs the critic as it is
            loss_module.value_estimator(data)
        replay_buffer.empty()
        # The loss reads a few of the ~65 keys a batch carries: sampling only those copies less.
        train_data = data.select(*train_keys, strict=False)
        replay_buffer.extend(train_data if run.recurrent else train_data.reshape(-1))
        update_start = time.perf_counter()
        actor_learns = run.frames > critic_burn_in_end(curriculum, cfg.train.critic_burn_in_frames)
        with set_recurrent_mode(run.recurrent):
            training_tds = ppo_epochs(update if actor_learns else critic_update, replay_buffer,
                                      run.planned_steps, cfg.algorithm.target_kl)
        check_finite(run)
        if actor_learns:  # the adaptive lr reads the actor's KL, which a burn-in holds at zero
            step_schedule(run.scheduler, training_tds)
        # After the update, which read this batch's log-probabilities at the std that sampled it.
        explore_std = set_exploration_std(policy, cfg.model, run.frames, cfg.train.total_frames)
        collector.update_policy_weights_()
        times["update"] = time.perf_counter() - update_start
        if curriculum.record(data, (run.iteration - 1) * cfg.train.rollout_steps):  # promote
            set_stage(env, curriculum.stage)
            set_chase_starts(env, cfg, curriculum.stage, run.device)
            progress.write(f"pursuit-train: stage {curriculum.stage} at {run.frames} frames "
                           f"({(time.perf_counter() - run_start) / 60.0:.1f} min), "
                           f"promoted by {curriculum.promotion_reasons[-1]}")
        now = time.perf_counter()
        times.update(iteration=now - iteration_start, elapsed=now - run_start)
        metrics = iteration_metrics(run, data, training_tds, times, actor_learns, explore_std)
        if logger is not None and run.iteration % cfg.logger.log_every == 0:
            logger.log_metrics(metrics, step=run.frames)
        progress.update(data.numel(), run.frames, metrics, now)
        out_of_time = deadline is not None and time.perf_counter() >= deadline
        periodic = cfg.train.checkpoint_every > 0 and run.iteration % cfg.train.checkpoint_every == 0
        if periodic or out_of_time or run.finished:
            ckpt.save(run, metrics, periodic=periodic)
        if out_of_time:
            say(f"time limit of {cfg.train.time_limit_min} min reached at {run.frames} frames",
                run.output_dir)
            break
        iteration_start = time.perf_counter()
    progress.close(run.checkpoint_dir / ckpt.LAST, cfg)  # the summary: the checkpoint, how to evaluate it
    collector.shutdown()
    if logger is not None:
        logger.close()
    return metrics


def make_updates(run) -> tuple:
    """The PPO step and the critic-only step (``train.critic_burn_in_frames``) in the dtype the run
    resolves (recorded in the config the logger and the checkpoints store; a resume keeps the
    checkpoint's), compiled as torchrl's PPO recipes do with ``train.compile``."""
    cfg = run.cfg
    stored_dtype = run.stored_cfg.train.update_dtype if run.stored_cfg is not None else None
    cfg.train.update_dtype, line = resolve_update_dtype(cfg.train.update_dtype, run.device, stored_dtype)
    if line is not None:
        say(line, run.output_dir)
    bf16 = cfg.train.update_dtype == "bfloat16"
    update = make_update(run.loss_module, run.optim, cfg.train.max_grad_norm, bf16)
    critic_update = make_update(run.loss_module, run.optim, cfg.train.max_grad_norm, bf16, actor=False)
    if cfg.train.compile:  # the loss, backward, clip and Adam step
        update, critic_update = torch.compile(update), torch.compile(critic_update)
    return update, critic_update


def check_finite(run) -> None:
    """A backstop behind make_update's skip: a run whose weights are gone writes no checkpoint
    over the good ones and stops, rather than play out its budget on NaN."""
    if all(bool(torch.isfinite(p).all()) for p in run.loss_module.parameters()):
        return
    last = run.checkpoint_dir / "last.pt"
    raise DivergedError(
        f"iteration {run.iteration}: the networks' parameters are not finite (the run diverged) and "
        f"nothing after {'the last checkpoint, ' + str(last) if last.is_file() else 'the start'} "
        f"is saved; resume from it with train.resume=<checkpoint> or change the settings")


def iteration_metrics(run, data, training_tds, times, actor_learns: bool, explore_std) -> dict:
    """The iteration's row of the train log (logging_utils.batch_metrics and the update's state)."""
    cfg = run.cfg
    metrics = batch_metrics(data, training_tds, run.planned_steps, current_lr(run.optim), run.curriculum,
                            times, run.frames, run.iteration, cfg.model.residual_scale,
                            gated=cfg.train.curriculum.visibility_gate)
    metrics["train/actor_learns"] = float(actor_learns)
    if explore_std is not None:
        metrics["train/explore_std"] = explore_std  # the std the next batch samples at
    return metrics


def ppo_epochs(update, replay_buffer, planned_steps: int, target_kl: float | None) -> list:
    """The batch's epochs of minibatch steps; each step's losses and diagnostics. With
    ``algorithm.target_kl`` they stop once a minibatch's policy has moved this far from the
    collecting one (measured before that step): torchrl's kl_approx is the k1 estimate
    mean(log pi_old - log pi), which a minibatch can draw below zero; its magnitude is what the
    bound reads."""
    training_tds = []
    for _ in range(planned_steps):
        training_tds.append(update(replay_buffer.sample()))
        if target_kl is not None and abs(float(training_tds[-1]["kl_approx"])) > target_kl:
            break
    return training_tds


def set_exploration_std(policy, model_cfg, frames: int, total_frames: int) -> float | None:
    """``model.explore_std_final``: the action form's constant std after ``frames`` frames, linear
    from ``model.explore_std`` at frame 0 to ``explore_std_final`` at ``train.total_frames``,
    written into the actor (``ResidualCommand.set_std``; the loss reads the same tensor). Returns
    it; None when the std is constant. A resumed run recomputes it from its frame count."""
    final = model_cfg.get("explore_std_final")
    if final is None:
        return None
    start = float(model_cfg.explore_std)
    std = start + (float(final) - start) * min(1.0, frames / total_frames)
    for module in policy.modules():
        if isinstance(module, ResidualCommand):
            module.set_std(std)
    return std


def critic_burn_in_end(curriculum, burn_in_frames: int) -> int:
    """The frame count up to which only the critic learns: ``train.critic_burn_in_frames`` from
    the run's start and from its last promotion (the curriculum keeps the promotions, so a resumed
    run reads the same)."""
    last_promotion = curriculum.promotions[-1][0] if curriculum.promotions else 0
    return last_promotion + burn_in_frames if burn_in_frames else 0


class DivergedError(PursuitError):
    """A training run whose parameters stopped being finite; the message names the checkpoint to
    resume from."""


def say(line: str, output_dir: str | Path | None = None) -> None:
    """One line to stderr, and to the run folder's ``train.log`` when given (a batch job's log)."""
    print(f"pursuit-train: {line}", file=sys.stderr)
    if output_dir is not None:
        append_line(output_dir, line)


def make_update(loss_module, optim, max_grad_norm: float | None, bf16: bool = False, actor: bool = True):
    """One PPO step on a minibatch, returning its losses and diagnostics, detached.

    Actor and critic gradients are clipped apart, each to ``max_grad_norm`` (one clip over both
    let the actor's larger gradients shrink the critic's steps); ``grad_norm`` and
    ``critic_grad_norm`` are the norms before clipping. ``bf16``: the loss forward under
    torch.autocast in bfloat16, the backward outside it (torch's autocast recipe). ``actor=False``:
    the critic's loss alone (``train.critic_burn_in_frames``). A step whose gradients are not finite
    is skipped (``skipped`` 1), so one NaN gradient cannot spread to every parameter; the incident
    that made it a rule is in docs/training.md ("Learning") and its dated note."""
    actor_params = list(loss_module.actor_network_params.values(True, True))
    critic_params = list(loss_module.critic_network_params.values(True, True))
    max_norm = max_grad_norm or float("inf")
    device = actor_params[0].device  # the autocast's device type follows the networks' (cpu, cuda)

    def update(minibatch):
        with autocast(device, bf16):
            loss_vals = loss_module(minibatch)
        loss_value = sum(loss_vals[key] for key in (LOSS_KEYS if actor else ("loss_critic",)))
        loss_value.backward()
        actor_norm = torch.nn.utils.clip_grad_norm_(actor_params, max_norm)
        critic_norm = torch.nn.utils.clip_grad_norm_(critic_params, max_norm)
        finite = bool(torch.isfinite(actor_norm) & torch.isfinite(critic_norm))
        if finite:
            optim.step()
        optim.zero_grad()
        diagnostics = loss_vals.select(*LOSS_KEYS, *DIAGNOSTIC_KEYS, strict=False).detach()
        return diagnostics.update({"grad_norm": actor_norm, "critic_grad_norm": critic_norm,
                                   "skipped": torch.tensor(0.0 if finite else 1.0)})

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


def run_job(cfg: DictConfig, output_dir: Path) -> float:
    """One job of the app: check the run folder, train, return the objective (what a sweep reads)."""
    check_run(cfg, output_dir)
    try:
        metrics = train(cfg, output_dir)
    except KeyboardInterrupt:
        hydra_cfg = HydraConfig.get()
        line = interrupted_line(output_dir, hydra_cfg.overrides.task)
        append_line(output_dir, line)
        if hydra_cfg.mode == RunMode.MULTIRUN:
            raise
        print(f"pursuit-train: {line}", file=sys.stderr)
        sys.exit(130)  # the shell's code for a run ended by Ctrl-C
    except Exception as err:
        # The front door prints the one line; train.log, which a batch job reads, says it too,
        # with the checkpoint the run can resume from.
        append_line(output_dir, stopped_line(output_dir, err))
        raise
    return objective(cfg, metrics, output_dir)


def objective(cfg: DictConfig, metrics: dict, output_dir: str | Path) -> float:
    """The number the app returns, what a sweep maximises: ``train.objective``, a metric of the
    run's last iteration (NaN when the run did not log it, which a search records as failed);
    written to ``objective.json`` in the run dir."""
    value = float(metrics.get(cfg.train.objective, float("nan")))
    text = json.dumps({"key": cfg.train.objective, "value": value if math.isfinite(value) else None})
    (Path(output_dir) / "objective.json").write_text(text + "\n")
    return value


def explain(exc: BaseException) -> BaseException:
    """A search's sweeper missing names the extra that installs it."""
    if "hydra/sweeper" in str(exc) and not _sweep_extra_installed():
        return MissingExtraError("a search (hydra/sweeper=pursuit_optuna, +sweep=...) needs the optional "
                                 "'sweep' extra (optuna is not installed); install it with "
                                 "pip install 'pursuit[sweep]' (or pip install -e '.[sweep]' in a clone)")
    return exc


def _sweep_extra_installed() -> bool:
    try:
        import optuna  # noqa: F401
    except ImportError:
        return False
    return True


def main(argv: list[str] | None = None) -> None:
    """Console entry point (`pursuit-train`) through the front door: bad input prints one line and
    exits 2. A failing job of a multirun is left to its launcher (a search records the trial as
    failed and goes on); a plain multirun reports it on one line."""
    code = run_hydra("pursuit-train: error", CONF_DIR, "config", run_job, argv, precheck=check_arguments,
                     explain=explain, search_jobs_raise=True)
    if code:
        sys.exit(code)


if __name__ == "__main__":
    main()
