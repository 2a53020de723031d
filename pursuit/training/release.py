"""`pursuit-release run=RUN_DIR out=models/NAME [eval=EVAL_DIR]`: ship a training run as models/ does.

    pursuit-release run=outputs/train/ours_lite_s0 out=models/ours_lite_s0 \\
        eval=outputs/eval/main/ours_lite_s0

Writes into ``out`` (a new or empty folder, or one released before with ``overwrite=true``):

- ``last.pt``: the run's last checkpoint without the running episodes only a resume reads
  (`checkpoint.release_copy`), re-digested; it loads with ``weights_only=True``;
- ``config.yaml``: the checkpoint's resolved config, readable;
- ``climb.txt``: the curriculum climb (frames and minutes to each stage, and what promoted it;
  `pursuit.training.climb`), naming ``out`` rather than the run's own folder;
- ``eval_main_summary.json``: with ``eval=``, the summary of a `pursuit-eval suite=main` of this
  very checkpoint (its eval_meta.json must name the same baseline, training seed, iteration and
  frames, else one line says which differs);
- ``csv/<name>/scalars/``: the training log's main series (`LOG_SERIES`), values to 6 significant
  digits (~270 KB for an 8 M-frame run, against ~2 MB for the whole log), which
  `pursuit-report --curves models` plots.

`check_release(folder)` checks a released folder against its own checkpoint: config, climb and
evaluation summary (tests/test_models.py runs it on every shipped folder).
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from pursuit.cli_args import parse_key_values
from pursuit.errors import PursuitError
from pursuit.front_door import run_command
from pursuit.training.checkpoint import LAST, load_checkpoint, release_copy
from pursuit.training.climb import climb, format_climb, log_scalars

PROG = "pursuit-release"

# The series a shipped run keeps: outcome, curriculum, exploration, PPO health and time.
LOG_SERIES = (
    "episode/success", "episode/collision", "episode/timeout", "episode/return", "episode/length",
    "curriculum/stage", "curriculum/recent_success", "explore/action_std", "explore/residual",
    "time/elapsed_s", "train/kl_approx", "train/clip_fraction", "train/explained_variance",
    "train/update_fraction", "train/skipped_steps",
)
FILES = ("last.pt", "config.yaml", "climb.txt", "eval_main_summary.json", "csv")
# What identifies a checkpoint in an evaluation's eval_meta.json ("source") and in the checkpoint.
_IDENTITY = {"baseline": "baseline", "train_seed": "seed", "iteration": "iteration", "frames": "frames"}


class ReleaseError(PursuitError):
    """A run, evaluation or output folder that cannot be released."""


@dataclass
class ReleaseConfig:
    run: str | None = None  # a pursuit-train run dir (checkpoints/last.pt and its csv log)
    out: str | None = None  # the folder to write, e.g. models/ours_lite_s0
    eval: str | None = None  # a pursuit-eval suite=main output dir of this checkpoint (optional)
    overwrite: bool = False  # replace an earlier release in `out`


def _write_text(path: Path, text: str) -> None:
    """Write atomically: a reader never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def checkpoint_identity(payload: dict) -> dict:
    """Baseline, training seed, iteration and frames of a checkpoint, named as eval_meta.json names them."""
    return {meta_key: payload.get(key) for meta_key, key in _IDENTITY.items()}


def _summary_problem(payload: dict, meta: dict) -> str | None:
    """Why an evaluation's meta is not a `main` evaluation of this checkpoint (None when it is)."""
    if meta.get("suite") != "main":
        return f"is the {meta.get('suite')!r} suite, not `main`"
    source = meta.get("source") or {}
    for key, value in checkpoint_identity(payload).items():
        if source.get(key) != value:
            return f"evaluated another checkpoint ({key} {source.get(key)!r}, this one's {value!r})"
    return None


def check_eval_of(payload: dict, eval_dir: Path) -> dict:
    """The summary of ``eval_dir`` if it is a `main` evaluation of this checkpoint, else one line."""
    summary_path = eval_dir / "summary.json"
    if not summary_path.is_file():
        raise ReleaseError(f"eval={eval_dir} holds no summary.json; give the output dir of "
                           f"`pursuit-eval checkpoint=RUN suite=main`")
    try:
        summary = json.loads(summary_path.read_text())
    except json.JSONDecodeError as err:
        raise ReleaseError(f"{summary_path} is unreadable json ({err.msg}); evaluate the run again") from None
    problem = _summary_problem(payload, summary.get("meta") or {})
    if problem:
        raise ReleaseError(f"eval={eval_dir} {problem}; evaluate this run's last.pt with suite=main")
    return summary


def _log_subset(scalars: Path, dest: Path) -> int:
    """Copy `LOG_SERIES` at 6 significant digits (frames as integers); returns the series written."""
    written = 0
    for name in LOG_SERIES:
        src = scalars / f"{name}.csv"
        if not src.is_file():
            continue  # an older run's log without this series
        rows = [line.split(",") for line in src.read_text().splitlines() if line.strip()]
        out = dest / "csv" / scalars.parent.name / "scalars" / f"{name}.csv"
        out.parent.mkdir(parents=True, exist_ok=True)
        _write_text(out, "".join(f"{int(float(a))},{float(b):.6g}\n" for a, b, *_ in rows))
        written += 1
    return written


def release_run(run: str | Path, out: str | Path, eval_dir: str | Path | None = None,
                overwrite: bool = False) -> dict:
    """Write the release of ``run`` into ``out`` (see the module's text); returns what was written."""
    run, out = Path(run), Path(out)
    if not run.is_dir():
        raise ReleaseError(f"run={run} is not a folder; give a pursuit-train run dir")
    payload = load_checkpoint(run / "checkpoints" / LAST)
    scalars = log_scalars(run)
    summary = check_eval_of(payload, Path(eval_dir)) if eval_dir is not None else None
    c = climb(run)  # read everything before writing anything
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise ReleaseError(f"out={out} is not empty; pick a new folder, or overwrite=true to replace "
                               f"an earlier release there")
        strangers = sorted(p.name for p in out.iterdir() if p.name not in FILES)
        if strangers:
            raise ReleaseError(f"out={out} holds files a release does not write ({', '.join(strangers)}); "
                               f"pick another folder")
        shutil.rmtree(out / "csv", ignore_errors=True)
        (out / "eval_main_summary.json").unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    release_copy(run / "checkpoints" / LAST, out)
    _write_text(out / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(payload["config"])))
    _write_text(out / "climb.txt", format_climb(c, name=out.as_posix()))
    if summary is not None:
        _write_text(out / "eval_main_summary.json", json.dumps(summary, indent=2) + "\n")
    series = _log_subset(scalars, out)
    return {"out": out, "climb": c, "series": series, "summary": summary}


def _resolved(config) -> dict:
    # Earlier releases wrote some values as interpolations (${baseline.name}), later ones resolved.
    return OmegaConf.to_container(config, resolve=True)


def check_release(folder: str | Path) -> list[str]:
    """What is inconsistent in a released folder (empty when nothing): config.yaml against the
    checkpoint's config, climb.txt naming the folder, the evaluation summary of this checkpoint."""
    folder = Path(folder)
    payload = load_checkpoint(folder / LAST)
    problems = []
    config = folder / "config.yaml"
    if not config.is_file():
        problems.append("no config.yaml")
    elif _resolved(OmegaConf.load(config)) != _resolved(OmegaConf.create(payload["config"])):
        problems.append("config.yaml differs from the checkpoint's config")
    climb_txt = folder / "climb.txt"
    if not climb_txt.is_file():
        problems.append("no climb.txt")
    elif Path(climb_txt.read_text().split(":", 1)[0].split(" (")[0]).name != folder.name:
        problems.append(f"climb.txt does not name {folder.name}")
    summary_path = folder / "eval_main_summary.json"
    if summary_path.is_file():
        problem = _summary_problem(payload, json.loads(summary_path.read_text()).get("meta") or {})
        if problem:
            problems.append(f"eval_main_summary.json {problem}")
    return problems


def main(argv: list[str] | None = None) -> int:
    def body(args: list[str]) -> str:
        cfg = parse_key_values(ReleaseConfig, args, ReleaseError, "run=RUN_DIR out=models/NAME eval=EVAL_DIR")
        if not cfg.run or not cfg.out:
            raise ReleaseError("give run=RUN_DIR (a pursuit-train run) and out=FOLDER "
                               "(e.g. models/ours_lite_s0)")
        done = release_run(cfg.run, cfg.out, cfg.eval, overwrite=cfg.overwrite)
        c = done["climb"]
        return (f"wrote {done['out']}: last.pt, config.yaml, climb.txt (stage {c['stage']} after "
                f"{c['frames'] / 1e6:.2f} M frames){', eval_main_summary.json' if done['summary'] else ''} "
                f"and {done['series']} log series")

    argv = sys.argv[1:] if argv is None else list(argv)
    return run_command(PROG, lambda: f"{PROG}: {body(argv)}", doc=__doc__, argv=argv)


if __name__ == "__main__":
    sys.exit(main())
