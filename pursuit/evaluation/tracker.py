"""The experiment tracker of an evaluation or render run: a torchrl logger (wandb offline by default,
csv, tensorboard or none) with the per-setting scalars and the episode table."""

from __future__ import annotations

from pathlib import Path

from torchrl.record.loggers import get_logger

from pursuit.evaluation.metrics import EPISODE_COLUMNS
from pursuit.extras import require_extra
from pursuit.names import inside


class Tracker:
    """The run's experiment tracker (torchrl logger): per-setting scalars and the episode table."""

    def __init__(self, cfg, run_dir: Path, name: str, config: dict, group: str | None = None):
        self.backend = cfg.backend
        self.logger = None
        if cfg.backend == "none":
            return
        kwargs = {}
        if cfg.backend == "tensorboard":

            require_extra("tensorboard", "tensorboard", "tracker.backend=tensorboard")
        if cfg.backend == "wandb":
            kwargs["wandb_kwargs"] = {
                "offline": bool(cfg.offline),
                "project": cfg.project,
                "job_type": cfg.job_type,
                "group": group,  # the training runs of a baseline are grouped under its name too
                "config": config,
                "log_env_packages": False,
            }
        # csv and tensorboard write to <run_dir>/tracker/<name>: a name from a checkpoint or a map
        # path must not lead outside it
        folder = Path(run_dir) / "tracker"
        inside(folder / name, folder, f"the tracker's run name {name!r}")
        self.logger = get_logger(
            cfg.backend, logger_name=str(run_dir / "tracker"), experiment_name=name, **kwargs
        )

    def log_setting(self, setting: str, summary: dict, table) -> None:
        if self.logger is None:
            return
        for metric, values in summary["metrics"].items():
            for stat in ("mean", "std", "ci_low", "ci_high"):
                if values[stat] is not None:
                    self.logger.log_scalar(f"{setting}/{metric}_{stat}", values[stat], step=0)
        if self.backend == "wandb":
            import wandb  # heavy to import; loaded only when used

            rows = [[table[c][i].item() for c in EPISODE_COLUMNS] for i in range(len(table["seed"]))]
            self.logger.experiment.log(
                {f"{setting}/episodes": wandb.Table(columns=list(EPISODE_COLUMNS), data=rows)}
            )

    def close(self) -> None:
        if self.backend == "wandb" and self.logger is not None:
            self.logger.experiment.finish()
