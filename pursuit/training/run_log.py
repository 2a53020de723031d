"""The training log a batch job can read: plain lines on stdout and in ``train.log`` of the run folder.

A run without a terminal (``train.progress=false``: Slurm, ``nohup``, a sweep trial) has no bar, so
`RunLog` prints a status line every ``train.status_every`` iterations or ``train.status_seconds``
seconds (and after the first iteration, so a job shows it is alive at once): frames, frames/s,
stage, recent success, KL and the minutes left. Promotions and warnings get a line whatever the
bar does, and the run ends with a summary: frames, minutes, final stage, where the checkpoint is
and the command that evaluates it. Every line also goes to ``train.log`` (Hydra's job log, which
it appends to; nothing else of the run writes there), so the log outlives the job's stdout.
"""

from __future__ import annotations

import math
import shlex
import sys
from pathlib import Path

PREFIX = "pursuit-train: "


class RunLog:
    """Status lines and the end summary of one run (see the module docstring).

    ``total_frames``: the run's frame budget; ``frames``: where it starts (a resume's count);
    ``start``: its ``time.perf_counter()`` start; ``deadline``: the time limit's end (or None)."""

    def __init__(self, train_cfg, output_dir: str | Path, total_frames: int, frames: int, start: float,
                 deadline: float | None = None, stream=None):
        self.path = Path(output_dir) / "train.log"
        self.status = not train_cfg.progress  # the bar says the same when there is one
        self.every = int(train_cfg.status_every or 0)
        self.seconds = float(train_cfg.status_seconds or 0.0)
        self.total_frames, self.start_frames, self.start = int(total_frames), int(frames), start
        self.deadline = deadline
        self.stream = stream
        self.last_line_at: float | None = None
        self.frames = int(frames)
        self.stage = None

    def line(self, text: str, *, stdout: bool = True) -> None:
        """One line to stdout (unless the caller printed it above a bar) and to ``train.log``."""
        text = text if text.startswith(PREFIX) else PREFIX + text
        if stdout:
            print(text, file=self.stream or sys.stdout, flush=True)
        append_line(self.path.parent, text)

    def minutes_left(self, frames: int, now: float) -> float:
        """By the frames left at this process's mean rate, or by the time limit if that ends first."""
        elapsed = now - self.start
        rate = (frames - self.start_frames) / elapsed if elapsed > 0 else 0.0
        left = (self.total_frames - frames) / rate / 60.0 if rate > 0 else math.inf
        if self.deadline is not None:
            left = min(left, max(self.deadline - now, 0.0) / 60.0)
        return left

    def update(self, frames: int, metrics: dict, now: float) -> None:
        """After an iteration: a status line when one is due."""
        self.frames, self.stage = int(frames), metrics.get("curriculum/stage")
        if not self.status:
            return
        iteration = int(metrics["iteration"])
        due = (self.last_line_at is None  # the first iteration: the job is alive
               or (self.every > 0 and iteration % self.every == 0)
               or (self.seconds > 0 and now - self.last_line_at >= self.seconds))
        if not due:
            return
        self.last_line_at = now
        self.line(status_line(frames, self.total_frames, metrics, now - self.start,
                              self.minutes_left(frames, now)))

    def summary(self, checkpoint: Path | None, now: float, cfg) -> None:
        """The run's last lines: frames, minutes, final stage, why it stopped, the checkpoint and
        the command that evaluates it."""
        minutes = (now - self.start) / 60.0
        stage = "?" if self.stage is None else int(self.stage)
        why = "all its frames" if self.frames >= self.total_frames else "the time limit"
        self.line(f"done ({why}): {self.frames:,} frames ({self.frames - self.start_frames:,} in this run) "
                  f"in {minutes:.1f} min, final stage {stage}")
        if checkpoint is not None and Path(checkpoint).is_file():
            self.line(f"checkpoint: {checkpoint}")
            command = ["pursuit-eval", f"checkpoint={checkpoint}", *eval_args(cfg, self.stage)]
            self.line("evaluate it with: " + shlex.join(command))
        else:
            self.line("no checkpoint was written")


def append_line(output_dir: str | Path, text: str) -> None:
    """``text`` as one line of the run folder's ``train.log`` (the lines printed elsewhere too:
    the resume notice, the time limit, an error that stopped the run)."""
    text = text if text.startswith(PREFIX) else PREFIX + text
    try:
        path = Path(output_dir) / "train.log"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("a") as log:
            log.write(text + "\n")
    except OSError:  # a full or read-only disk must not stop the training it reports on
        pass


def status_line(frames: int, total: int, metrics: dict, elapsed_s: float, minutes_left: float) -> str:
    """``iteration 12: 98,304/50,000,000 frames (0.2 %), 1,234 frames/s, stage 2, recent success
    0.41, KL 0.0123, 3.2 min elapsed, 45.6 min left``."""
    def number(key: str, fmt: str) -> str:
        value = metrics.get(key, math.nan)
        return "n/a" if value is None or not math.isfinite(float(value)) else format(float(value), fmt)

    left = "n/a" if not math.isfinite(minutes_left) else f"{minutes_left:.1f}"
    return (f"iteration {int(metrics['iteration'])}: {frames:,}/{total:,} frames "
            f"({100.0 * frames / max(total, 1):.1f} %), {number('time/frames_per_s', ',.0f')} frames/s, "
            f"stage {int(metrics['curriculum/stage'])}, "
            f"recent success {number('curriculum/recent_success', '.2f')}, "
            f"KL {number('train/kl_approx', '.4f')}, {elapsed_s / 60.0:.1f} min elapsed, {left} min left")


def eval_args(cfg, stage) -> list[str]:
    """The ``pursuit-eval`` arguments beside the checkpoint: the main suite, on the run's map and
    at the stage it reached when those are not the suite's own (Stage 5 of the Stage-5 map)."""
    args = ["suite=main"]
    if str(cfg.env.map) != "stage5":
        args.append(f"suite.map={cfg.env.map}")
    if stage is not None and int(stage) != 5:
        args.append(f"suite.stage={int(stage)}")
    return args
