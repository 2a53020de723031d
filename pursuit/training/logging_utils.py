"""Tracker set-up (torchrl loggers) and the metrics of one training batch."""

from __future__ import annotations

import difflib
import math
import time
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.record.loggers import Logger, get_logger

from pursuit.config import ConfigError
from pursuit.env.keys import LOC, RESIDUAL, SCALE
from pursuit.extras import require_extra
from pursuit.names import inside, plain_name
from pursuit.training.run_log import RunLog

EPISODE_FLAGS = ("success", "clean_success", "collision", "timeout")


# Every metric a training batch logs (batch_metrics), besides one reward/<term> per reward term:
# what train.objective may name.
METRIC_KEYS = frozenset({
    "episode/count", "episode/success", "episode/clean_success", "episode/collision", "episode/timeout",
    "episode/length", "episode/return", "episode/explored_ratio", "env/explored_ratio", "env/nan_actions",
    "episode/per_M_frames", "episode/captures_per_M_frames", "episode/chase_starts", "episode/chase_success",
    *(f"train/{k}" for k in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "kl_approx",
                             "clip_fraction", "explained_variance", "ESS", "grad_norm", "critic_grad_norm",
                             "update_fraction", "skipped_steps", "lr", "actor_learns", "explore_std")),
    "explore/action_std", "explore/residual", "curriculum/stage", "curriculum/recent_success",
    "curriculum/gate_tau", "time/frames_per_s", "time/collect_s", "time/update_s", "time/elapsed_s",
    "frames", "iteration",
})


def check_objective(key: str) -> None:
    """``train.objective`` names a logged metric; a mistyped one wrote {"value": null} unnoticed."""
    if key in METRIC_KEYS or (key.startswith("reward/") and len(key) > len("reward/")):
        return

    near = difflib.get_close_matches(key, sorted(METRIC_KEYS), n=1)
    hint = f"did you mean {near[0]}?" if near else "e.g. curriculum/recent_success or episode/success"
    raise ConfigError(f"train.objective={key!r} is not a metric the run logs ({hint}); see docs/sweeps.md")


def run_name(cfg) -> str:
    """The run's name in its tracker and, for csv and tensorboard, its log folder: a plain name."""
    return plain_name(cfg.logger.name or f"{cfg.baseline.name}_s{cfg.seed}", "logger.name")


def make_logger(cfg, output_dir: str | Path, extra_config: dict | None = None) -> Logger | None:
    """A torchrl logger writing under ``output_dir``: one run per job, grouped by baseline, named
    by baseline and seed, with the full resolved config attached."""
    backend = cfg.logger.backend
    if backend == "none":
        return None
    config = OmegaConf.to_container(cfg, resolve=True)
    config.update(extra_config or {})
    name = run_name(cfg)
    if backend == "wandb":
        wandb_kwargs = {
            "offline": cfg.logger.mode == "offline",
            "mode": cfg.logger.mode,
            "project": cfg.logger.project,
            "group": cfg.logger.group or cfg.baseline.name,
            "job_type": cfg.logger.job_type,
            "config": config,
            "log_env_packages": False,
        }
        return get_logger("wandb", logger_name=str(output_dir), experiment_name=name,
                          wandb_kwargs=wandb_kwargs)
    if backend == "tensorboard":

        require_extra("tensorboard", "tensorboard", "logger=tensorboard")
    log_dir = Path(output_dir) / backend
    inside(log_dir / name, log_dir, f"logger.name={name!r}")  # torchrl writes to log_dir/name
    logger = get_logger(backend, logger_name=str(log_dir), experiment_name=name)
    logger.log_hparams(_flatten(config))
    return logger


def _flatten(tree: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value if isinstance(value, (int, float, str, bool)) else str(value)
    return flat


def episode_metrics(data) -> dict[str, float]:
    """Per-episode metrics of the episodes that ended in a collected batch ``[E, T]``.

    Reads the env's root ``("next", "info", ...)`` entries at done steps; nan when no episode
    ended. (The curriculum window counts those begun in the current stage: ``Curriculum.record``.)
    """
    done = data.get(("next", "done")).squeeze(-1)
    info = data.get(("next", "info"))[done]
    metrics = {"episode/count": float(done.sum()),
               # Per million frames, so runs of other batch sizes compare: the learning signal's rate.
               "episode/per_M_frames": 1e6 * float(done.sum()) / max(1, done.numel())}
    for flag in EPISODE_FLAGS:
        if flag in info.keys():
            metrics[f"episode/{flag}"] = _mean(info.get(flag))
    if "success" in info.keys():
        captures = float(info.get("success").sum())
        metrics["episode/captures_per_M_frames"] = 1e6 * captures / max(1, done.numel())
    if "chase_start" in info.keys():
        chase = info.get("chase_start").reshape(-1)
        metrics["episode/chase_starts"] = float(chase.sum())
        if bool(chase.any()):
            metrics["episode/chase_success"] = _mean(info.get("success").reshape(-1)[chase])
    if "episode_steps" in info.keys():
        metrics["episode/length"] = _mean(info.get("episode_steps"))
    # The team return (SPEC §6: the mean reward over alive pursuers, summed over the episode).
    has_return = "episode_return" in info.keys()
    metrics["episode/return"] = _mean(info.get("episode_return")) if has_return else math.nan
    explored = data.get(("next", "info", "explored_ratio"), None)
    if explored is not None:
        metrics["episode/explored_ratio"] = _mean(explored[done]) if bool(done.any()) else math.nan
        metrics["env/explored_ratio"] = _mean(explored)
    return metrics


def nan_action_metrics(data) -> dict[str, float]:
    """``env/nan_actions``: agent-steps of the batch whose action had a NaN component (the env
    reads it as 0 and flags it in ``("agents", "info", "nan_action")``); nonzero means the policy
    diverged somewhere, which would otherwise train on silently."""
    flags = data.get(("next", "agents", "info", "nan_action"), None)
    return {} if flags is None else {"env/nan_actions": float(flags.sum())}


def reward_term_metrics(data) -> dict[str, float]:
    """Mean per-agent, per-step value of each reward term ``("next", "agents", "info", "r_<term>")``."""
    agents_info = data.get(("next", "agents", "info"), None)
    if agents_info is None:
        return {}
    return {f"reward/{key[2:]}": _mean(agents_info.get(key)) for key in agents_info.keys()
            if isinstance(key, str) and key.startswith("r_")}


def exploration_metrics(data, residual_scale: float = 1.0) -> dict[str, float]:
    """How far the sampling explores, in action units, over a collected batch.

    ``explore/action_std``: the std of the sampled action about its mean. The residual actor's
    ``action`` form samples a Normal in action units (its scale); a TanhNormal's std in action
    units is, to first order, its scale times the tanh's slope at the loc, ``1 - tanh(loc)^2``,
    which is what hides a collapsed exploration on a saturated axis. ``explore/residual``: the
    mean |residual| the action form's network adds to its command (action units)."""
    loc, scale = data.get(LOC, None), data.get(SCALE, None)
    if loc is None or scale is None:
        return {}
    residual = data.get(RESIDUAL, None)
    if residual is not None:
        return {"explore/action_std": _mean(scale),
                "explore/residual": _mean(residual_scale * torch.tanh(residual).abs())}
    return {"explore/action_std": _mean(scale * (1 - torch.tanh(loc) ** 2))}


def _mean(x: torch.Tensor) -> float:
    return float(x.float().mean()) if x.numel() else math.nan


def update_metrics(training_tds: list, planned_steps: int) -> dict[str, float]:
    """The update's losses and diagnostics, means over the minibatch steps it took (a step skipped
    for non-finite gradients is counted in ``train/skipped_steps`` and left out of the means: its
    losses are the non-finite ones it skipped), and the share of the planned steps it ran."""
    steps = torch.stack(training_tds).float()
    skipped = steps["skipped"].bool()  # every step of make_update says whether it was skipped
    losses = (steps[~skipped] if bool((~skipped).any()) else steps).mean().exclude("skipped")
    return {**{f"train/{k}": float(v) for k, v in losses.items()},
            "train/update_fraction": len(training_tds) / planned_steps,
            "train/skipped_steps": float(skipped.sum())}


def batch_metrics(data, training_tds: list, planned_steps: int, lr: float, curriculum, times: dict,
                  frames: int, iteration: int, residual_scale: float, gated: bool = True) -> dict[str, float]:
    """Every metric of one training batch: its episodes, reward terms, NaN actions, the update's
    losses and diagnostics (`update_metrics`), exploration, curriculum and timing."""
    return {
        **episode_metrics(data),
        **reward_term_metrics(data),
        **nan_action_metrics(data),
        **update_metrics(training_tds, planned_steps),
        "train/lr": lr,
        **exploration_metrics(data, residual_scale),
        "curriculum/stage": curriculum.stage,
        "curriculum/recent_success": curriculum.success_rate,
        "curriculum/gate_tau": (curriculum.gate_tau or 0.0) if gated else 0.0,  # 0: no gate
        "time/frames_per_s": data.numel() / times["iteration"],
        "time/collect_s": times["collect"],
        "time/update_s": times["update"],
        "time/elapsed_s": times["elapsed"],
        "frames": frames,
        "iteration": iteration,
    }


class Progress:
    """The run's progress bar and its log (`pursuit.training.run_log.RunLog`). A time-limited run
    ends at its time budget long before its frame total (the default 50 M), so its bar counts
    seconds of the budget and shows the frames in the postfix; otherwise it counts frames. Warnings
    and promotions go above the bar and into ``train.log``; with ``train.progress=false`` the log
    prints status lines instead of a bar, and ``close`` ends the run with its summary."""

    def __init__(self, train_cfg, total_frames: int, frames: int, start: float,
                 output_dir: str | Path | None = None, deadline: float | None = None):
        from tqdm import tqdm  # heavy to import; loaded only when used

        self.timed = bool(train_cfg.time_limit_min)
        self.start = start
        self.shown = bool(train_cfg.progress)
        self.log = None if output_dir is None else RunLog(train_cfg, output_dir, total_frames, frames, start,
                                                          deadline)
        if self.timed:
            self.bar = tqdm(total=round(60.0 * train_cfg.time_limit_min), unit="s", dynamic_ncols=True,
                            disable=not train_cfg.progress, bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} s "
                            "[{elapsed}<{remaining}{postfix}]")
        else:
            self.bar = tqdm(total=total_frames, initial=frames, unit="frames", dynamic_ncols=True,
                            disable=not train_cfg.progress)

    def write(self, line: str) -> None:
        if self.shown or self.log is None:
            self.bar.write(line)
        if self.log is not None:
            self.log.line(line, stdout=not self.shown)

    def update(self, batch_frames: int, frames: int, metrics: dict, now: float) -> None:
        postfix = {"stage": metrics["curriculum/stage"],
                   "success": f"{metrics.get('episode/success', float('nan')):.2f}",
                   "fps": f"{metrics['time/frames_per_s']:.0f}"}
        if self.timed:
            self.bar.update(min(round(now - self.start), self.bar.total) - self.bar.n)
            postfix["frames"] = f"{frames / 1e6:.2f}M"
        else:
            self.bar.update(batch_frames)
        self.bar.set_postfix(postfix)
        if self.log is not None:
            self.log.update(frames, metrics, now)
        if metrics.get("train/skipped_steps"):
            self.write(f"pursuit-train: iteration {metrics['iteration']}: "
                       f"{metrics['train/skipped_steps']:.0f} minibatch step(s) had non-finite gradients "
                       f"and were skipped (parameters kept)")
        if metrics.get("env/nan_actions"):
            self.write(f"pursuit-train: iteration {metrics['iteration']}: {metrics['env/nan_actions']:.0f} "
                       f"agent-steps had a NaN action (read as 0); the policy has diverged")

    def close(self, checkpoint: Path | None = None, cfg=None) -> None:
        """Close the bar; with ``cfg``, end the log with the run's summary (``checkpoint``: its
        last checkpoint file)."""
        self.bar.close()
        if self.log is not None and cfg is not None:
            self.log.summary(checkpoint, time.perf_counter(), cfg)
