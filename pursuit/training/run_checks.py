"""`pursuit-train`'s checks of a job before it trains, and its line when Ctrl-C ends one.

Apart from the training loop (`pursuit.training.train`): what Hydra would act on before the job
(names that become its folder), what the job's folder already holds, and what an interrupt left.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import torch

from pursuit.config import ConfigError
from pursuit.names import check_override_names
from pursuit.training.checkpoint import LAST, owner
from pursuit.training.logging_utils import check_objective
from pursuit.world.cache import remove_orphan_temp_files

# Overrides that become paths before a job runs: group options are yaml files Hydra joins to conf/,
# and the names make the default run folder (outputs/train/<baseline.name>_s<seed>/...).
PATH_OVERRIDES = ("baseline", "experiment", "logger", "model", "algorithm", "baseline.name", "logger.name")


def check_arguments(argv: list[str]) -> None:
    """What Hydra would act on before the job's own checks: names that leave their folder, an empty
    run folder (the checkpoints would land in the current folder)."""
    check_override_names(argv, PATH_OVERRIDES)
    for arg in argv:
        key, _, value = arg.lstrip("+").partition("=")
        if key == "hydra.run.dir" and not value.strip():
            raise ConfigError("hydra.run.dir= is empty, which would write the run into the current folder; "
                              "give a folder, e.g. hydra.run.dir=outputs/train/my_run")


def check_run(cfg, output_dir: Path) -> None:
    """Before a job trains: its objective is a metric the run logs, and a fresh run does not write
    over another run's checkpoints (a reused hydra.run.dir). Also removes the temp files a run of
    this folder killed mid-write left (train() does too, but returns early on a finished resume)."""
    check_objective(cfg.train.objective)
    remove_orphan_temp_files(output_dir / "checkpoints")
    held = sorted((output_dir / "checkpoints").glob("*.pt")) if (output_dir / "checkpoints").is_dir() else []
    if not cfg.train.resume and held:
        raise ConfigError(f"{output_dir} already holds a run's checkpoints ({held[-1].name}), which a fresh "
                          f"run would overwrite; continue that run with train.resume={output_dir}, or start "
                          f"this one in a new folder (hydra.run.dir=...)")
    if cfg.train.resume == "auto" and held:
        # auto resumes the same baseline and seed only: over another's checkpoints in this folder
        # it would start afresh and overwrite them.
        theirs = owner(output_dir / "checkpoints" / LAST if (output_dir / "checkpoints" / LAST).is_file()
                       else held[-1])
        mine = (str(cfg.baseline.name), int(cfg.seed))
        if theirs is not None and theirs != mine:
            raise ConfigError(f"{output_dir} holds the checkpoints of {theirs[0]} seed {theirs[1]}; "
                              f"train.resume=auto resumes {mine[0]} seed {mine[1]} only, so this run would "
                              f"overwrite them; start it in a new folder (hydra.run.dir=...)")


def last_checkpoint(output_dir: Path) -> tuple[Path, object] | None:
    """(the run folder's last.pt, its iteration or "?") or None when nothing was saved yet."""
    last = Path(output_dir) / "checkpoints" / LAST
    if not last.is_file():
        return None
    try:  # the file a kill mid-save leaves is the previous, whole one (writes are atomic)
        return last, torch.load(last, map_location="cpu", weights_only=True).get("iteration", "?")
    except Exception:  # noqa: BLE001 - the line still names the file
        return last, "?"


def stopped_line(output_dir: Path, err: BaseException) -> str:
    """What an error that stopped a run left, for its train.log: the error's first line and the
    checkpoint it can resume from."""
    first = str(err).splitlines()[0] if str(err) else ""
    saved = last_checkpoint(output_dir)
    left = ("nothing was saved" if saved is None
            else f"resume from {saved[0]} (iteration {saved[1]}) with train.resume={saved[0]}")
    return f"stopped by an error: {type(err).__name__}: {first}; {left}"


def interrupted_line(output_dir: Path, overrides) -> str:
    """What a Ctrl-C left: the last checkpoint and the command that resumes from it (the run's own
    overrides, in a new run folder), or that nothing was saved yet."""
    saved = last_checkpoint(output_dir)
    if saved is None:
        return f"interrupted before the first checkpoint: nothing was saved in {output_dir}; rerun to start"
    last, iteration = saved
    kept = [o for o in overrides if o.lstrip("+").partition("=")[0] not in ("train.resume", "hydra.run.dir")]
    command = shlex.join(["pursuit-train", *kept, f"train.resume={last}"])
    return f"interrupted; saved {last} (iteration {iteration}); resume with: {command}"
