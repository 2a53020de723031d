"""The training log a batch job reads (pursuit.training.run_log) and pursuit-eval's closing table."""

from __future__ import annotations

import math
import re
import shlex
import sys

import pytest
from omegaconf import OmegaConf

from pursuit.training.run_log import RunLog, eval_args, status_line


def run_main(monkeypatch, module_main, *args) -> int:
    monkeypatch.setattr(sys, "argv", ["prog", *args])
    try:
        code = module_main()
    except SystemExit as exc:
        return int(exc.code or 0)
    return int(code or 0)


def test_a_run_without_a_terminal_says_it_is_alive_how_far_and_how_it_ended(monkeypatch, capsys, tmp_path):
    from pursuit.evaluation.eval import main as eval_main
    from pursuit.training.train import main as train_main

    run = tmp_path / "run"
    # 4 iterations of 128 frames; a 256-frame stage budget promotes to stage 2 half-way.
    code = run_main(monkeypatch, train_main, "+experiment=tiny", "train.total_frames=512",
                    "train.status_every=2", "train.curriculum.stage_frames=256", f"hydra.run.dir={run}")
    assert code == 0
    out = [line for line in capsys.readouterr().out.splitlines() if line.startswith("pursuit-train: ")]
    log = (run / "train.log").read_text().splitlines()
    assert [line for line in log if line.startswith("pursuit-train: ")] == out  # stdout and the file agree
    status = [line for line in out if re.match(r"pursuit-train: iteration \d+: ", line)]
    # the first iteration (alive at once), then every 2nd
    assert [int(line.split()[2].rstrip(":")) for line in status] == [1, 2, 4]
    assert "512/512 frames (100.0 %)" in status[-1] and "stage 2" in status[-1]
    for field in ("frames/s", "recent success", "KL", "min elapsed", "min left"):
        assert field in status[0]
    assert any(line.startswith("pursuit-train: stage 2 at 256 frames") for line in out)  # the promotion
    assert out[-3].startswith("pursuit-train: done (all its frames): 512 frames")
    assert "final stage 2" in out[-3]
    checkpoint = run / "checkpoints" / "last.pt"
    assert out[-2] == f"pursuit-train: checkpoint: {checkpoint}"
    command = shlex.split(out[-1].removeprefix("pursuit-train: evaluate it with: "))
    assert command == ["pursuit-eval", f"checkpoint={checkpoint}", "suite=main", "suite.map=tiny",
                       "suite.stage=2"]

    # The printed command runs (a short version of it) and ends with its summary table.
    code = run_main(monkeypatch, eval_main, *command[1:], "episodes=2", "seeds=1", "env.max_steps=20",
                    "tracker.backend=none", f"hydra.run.dir={tmp_path / 'eval'}")
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-4].startswith("pursuit-eval: ours_lite on suite main (mean ± std over seeds")
    assert lines[-3].split() == ["setting", "episodes", "success", "collision", "timeout", "steps"]
    assert lines[-2].split()[:3] == ["nominal", "2", "0.000"]  # 20 steps: no capture, all time-outs
    assert "20.0" in lines[-2] and lines[-1] == f"pursuit-eval: episodes and summaries in {tmp_path / 'eval'}"


def _train_cfg(**values):
    return OmegaConf.create({"progress": False, "status_every": 0, "status_seconds": 60.0, **values})


def test_status_lines_come_by_iterations_or_seconds(tmp_path, capsys):
    log = RunLog(_train_cfg(), tmp_path, total_frames=1000, frames=0, start=0.0)
    metrics = {"curriculum/stage": 1, "time/frames_per_s": 10.0}
    for iteration, now in [(1, 1.0), (2, 30.0), (3, 62.0), (4, 100.0), (5, 125.0)]:
        log.update(100 * iteration, {**metrics, "iteration": iteration}, now)
    printed = [line.split()[2] for line in capsys.readouterr().out.splitlines()]
    assert printed == ["1:", "3:", "5:"]  # the first, then 60 s after the last line
    assert len((tmp_path / "train.log").read_text().splitlines()) == 3
    quiet = RunLog(_train_cfg(progress=True), tmp_path / "bar", total_frames=1000, frames=0, start=0.0)
    quiet.update(100, {**metrics, "iteration": 1}, 1.0)
    assert capsys.readouterr().out == ""  # the bar shows it


def test_minutes_left_by_frames_or_by_the_time_limit(tmp_path):
    log = RunLog(_train_cfg(), tmp_path, total_frames=10_000, frames=1_000, start=0.0)
    # 1,000 frames in 60 s since this process started: 8,000 left at 1,000/min
    assert log.minutes_left(2_000, 60.0) == pytest.approx(8.0)
    timed = RunLog(_train_cfg(), tmp_path, total_frames=10_000, frames=1_000, start=0.0, deadline=300.0)
    assert timed.minutes_left(2_000, 60.0) == pytest.approx(4.0)  # the time limit ends first
    assert math.isinf(log.minutes_left(1_000, 60.0))  # no frames yet: no estimate
    line = status_line(2_000, 10_000, {"iteration": 3, "curriculum/stage": 2, "time/frames_per_s": 16.7,
                                       "curriculum/recent_success": math.nan, "train/kl_approx": 0.01234},
                       60.0, math.inf)
    assert line == ("iteration 3: 2,000/10,000 frames (20.0 %), 17 frames/s, stage 2, recent success n/a, "
                    "KL 0.0123, 1.0 min elapsed, n/a min left")


def test_the_evaluation_command_names_the_map_and_stage_only_when_they_differ():
    stage5 = OmegaConf.create({"env": {"map": "stage5"}})
    assert eval_args(stage5, 5) == ["suite=main"]
    assert eval_args(OmegaConf.create({"env": {"map": "canyon_0.16"}}), 3) == [
        "suite=main", "suite.map=canyon_0.16", "suite.stage=3"]


def test_train_log_holds_the_resume_notice_and_the_error_that_stopped_a_run(monkeypatch, capsys, tmp_path):
    """A batch job reads train.log: a resumed run's notice is there, and a run stopped by an error
    ends it with the error's line and the checkpoint to resume from (it ended with nothing)."""
    import pursuit.training.train as train_module

    run = tmp_path / "run"
    tiny = ["+experiment=tiny", "train.total_frames=256", "train.checkpoint_every=1"]
    assert run_main(monkeypatch, train_module.main, *tiny, f"hydra.run.dir={run}") == 0
    last = run / "checkpoints" / "last.pt"

    def boom(*args, **kwargs):
        raise RuntimeError("boom in the update")

    monkeypatch.setattr(train_module, "ppo_epochs", boom)
    resumed = tmp_path / "resumed"
    # a bug, not bad input: the front door lets it through
    with pytest.raises(RuntimeError, match="boom"):
        run_main(monkeypatch, train_module.main, *tiny[:1], "train.total_frames=512",
                 "train.checkpoint_every=1", f"train.resume={last}", f"hydra.run.dir={resumed}")
    capsys.readouterr()
    log = (resumed / "train.log").read_text().splitlines()
    assert any(line.startswith(f"pursuit-train: resuming {last} at iteration 2") for line in log)
    assert log[-1].startswith("pursuit-train: stopped by an error: RuntimeError: boom in the update; ")
    assert log[-1].endswith("nothing was saved")  # into this run's folder: the resume's source is intact
