"""A training run as one object: what ``pursuit-train`` builds once and its loop reads and moves.

``pursuit.training.builders.build_run`` makes one from a config (env, policy, critic, loss,
optimiser, lr schedule, curriculum, the checkpoint it resumes); ``make_collector`` and
``make_replay_buffer`` add the collection side; ``pursuit.training.checkpoint`` saves a run
(``save``) and restores one (``resume``, ``continue_run``). The counters move as the loop runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from omegaconf import DictConfig
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import TransformedEnv
from torchrl.objectives import LossModule

from pursuit.training.curriculum import Curriculum


@dataclass
class Run:
    cfg: DictConfig
    output_dir: Path
    device: torch.device
    env: TransformedEnv
    policy: nn.Module
    critic: nn.Module
    loss_module: LossModule
    optim: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    curriculum: Curriculum
    signature: dict  # what the weights fix (checkpoint.compatibility_signature)
    n_iterations: int  # the run's planned iterations, resumed ones included
    resume_path: Path | None = None  # the checkpoint it resumes, if any
    payload: dict | None = None  # that checkpoint
    stored_cfg: DictConfig | None = None  # that checkpoint's config
    collector: Collector | None = None  # built after the stage is set (its reset reads it)
    iteration: int = 0
    frames: int = 0

    @property
    def frames_per_batch(self) -> int:
        return self.cfg.train.num_envs * self.cfg.train.rollout_steps

    @property
    def recurrent(self) -> bool:
        return self.cfg.model.name == "gru"

    @property
    def planned_steps(self) -> int:
        """Minibatch steps a batch's epochs plan (``algorithm.target_kl`` may stop them early)."""
        return self.cfg.train.num_epochs * (self.frames_per_batch // self.cfg.train.minibatch_size)

    @property
    def checkpoint_dir(self) -> Path:
        return self.output_dir / "checkpoints"

    @property
    def finished(self) -> bool:
        return self.iteration >= self.n_iterations
