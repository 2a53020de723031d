"""`pursuit-release`: a tiny training run and its `main` evaluation shipped as models/ ships them,
checked against the run's own files; bad input is one line."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from pursuit.config import CONF_DIR
from pursuit.evaluation.eval import main as eval_main
from pursuit.training.checkpoint import load_checkpoint
from pursuit.training.climb import climb, format_climb
from pursuit.training.release import LOG_SERIES, ReleaseError, check_release, main, release_run
from pursuit.training.train import train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A two-stage tiny run (Stage 1 left by its 32-frame budget) and a `main` evaluation of it."""
    from pursuit.config import register_configs

    root = tmp_path_factory.mktemp("release")
    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose("config", overrides=[
            "env.map=tiny", "env.max_steps=60", "logger=csv", "train.num_envs=4", "train.rollout_steps=8",
            "train.total_frames=96", "train.minibatch_size=32", "train.num_epochs=1", "train.progress=false",
            "model.actor_cells=[16]", "model.critic_cells=[16]", "train.curriculum.start_stage=1",
            "train.curriculum.final_stage=2", "train.curriculum.stage_frames=32",
        ])  # fmt: skip
    train(cfg, root / "train")
    evaluation = root / "eval"
    assert eval_main([f"checkpoint={root / 'train'}", "suite=main", "suite.map=tiny", "suite.stage=1",
                      "episodes=2", "seeds=[0]", "env.max_steps=30", "stats.n_boot=20",
                      f"hydra.run.dir={evaluation}", "tracker.backend=none"]) == 0  # fmt: skip
    return root / "train", evaluation


def test_a_release_holds_the_runs_weights_config_climb_summary_and_log(run, tmp_path):
    train_dir, evaluation = run
    out = tmp_path / "models" / "ours_lite_s0"
    done = release_run(train_dir, out, evaluation)
    files = ["climb.txt", "config.yaml", "csv", "eval_main_summary.json", "last.pt"]
    assert sorted(p.name for p in out.iterdir()) == files
    source, shipped = load_checkpoint(train_dir / "checkpoints" / "last.pt"), load_checkpoint(out / "last.pt")
    assert "episodes" in source and "episodes" not in shipped  # the running episodes stay behind
    for key, value in source["policy"].items():
        assert torch.equal(shipped["policy"][key], value), key
    assert OmegaConf.load(out / "config.yaml") == OmegaConf.create(source["config"])
    c = climb(train_dir)
    assert [p["stage"] for p in c["promotions"]] == [2] and c["promotions"][0]["cause"] == "frame budget"
    assert (out / "climb.txt").read_text() == format_climb(c, name=out.as_posix())
    assert json.loads((out / "eval_main_summary.json").read_text()) == json.loads(
        (evaluation / "summary.json").read_text())
    # Every series the log has, at 6 significant digits, frames as integers.
    scalars = next(train_dir.glob("csv/*/scalars"))
    kept = sorted(out.glob("csv/*/scalars/**/*.csv"))
    assert done["series"] == len(kept) >= 10
    for path in kept:
        name = path.relative_to(next(out.glob("csv/*/scalars"))).as_posix()
        assert name[: -len(".csv")] in LOG_SERIES
        original = [line.split(",") for line in (scalars / name).read_text().splitlines()]
        ours = [line.split(",") for line in path.read_text().splitlines()]
        assert [int(a) for a, _ in ours] == [int(float(a)) for a, *_ in original]
        for (_, b), (_, v, *_) in zip(ours, original, strict=True):
            assert float(b) == pytest.approx(float(v), rel=1e-5, abs=1e-12, nan_ok=True)
    assert check_release(out) == []


def test_check_release_finds_a_changed_config_and_a_foreign_summary(run, tmp_path):
    train_dir, evaluation = run
    out = tmp_path / "ours_lite_s0"
    release_run(train_dir, out, evaluation)
    config = OmegaConf.load(out / "config.yaml")
    config.seed = 7
    (out / "config.yaml").write_text(OmegaConf.to_yaml(config))
    summary = json.loads((out / "eval_main_summary.json").read_text())
    summary["meta"]["source"]["iteration"] += 1
    (out / "eval_main_summary.json").write_text(json.dumps(summary))
    (out / "climb.txt").write_text("models/other_s0: stage 2\n")
    problems = check_release(out)
    assert len(problems) == 3
    assert "config.yaml differs" in problems[0] and "does not name" in problems[1]
    assert "evaluated another checkpoint (iteration" in problems[2]


def test_an_evaluation_of_another_checkpoint_is_refused_before_anything_is_written(run, tmp_path):
    train_dir, evaluation = run
    other = tmp_path / "eval"
    shutil.copytree(evaluation, other)
    summary = json.loads((other / "summary.json").read_text())
    summary["meta"]["source"]["frames"] = 1
    (other / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ReleaseError, match=r"evaluated another checkpoint \(frames 1"):
        release_run(train_dir, tmp_path / "out", other)
    assert not (tmp_path / "out").exists()
    summary["meta"]["suite"] = "speed"
    (other / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ReleaseError, match="is the 'speed' suite"):
        release_run(train_dir, tmp_path / "out", other)


def test_a_release_replaces_only_an_earlier_release(run, tmp_path):
    train_dir, evaluation = run
    out = tmp_path / "ours_lite_s0"
    release_run(train_dir, out, evaluation)
    with pytest.raises(ReleaseError, match="is not empty; pick a new folder, or overwrite=true"):
        release_run(train_dir, out)
    release_run(train_dir, out, overwrite=True)  # without eval=: the old summary goes
    assert not (out / "eval_main_summary.json").exists() and check_release(out) == []
    (out / "notes.md").write_text("mine")
    with pytest.raises(ReleaseError, match=r"holds files a release does not write \(notes.md\)"):
        release_run(train_dir, out, overwrite=True)


@pytest.mark.parametrize(("args", "expected"), [
    ([], "give run=RUN_DIR"),
    (["run=/no/such/run", "out=x"], "run=/no/such/run is not a folder"),
    (["run", "out=x"], "is not key=value"),
    (["runn=a"], "bad argument runn"),
    (["run=EVAL", "out=OUT"], "does not exist"),  # an evaluation dir is not a run: no checkpoint
])  # fmt: skip
def test_bad_input_is_one_line(run, tmp_path, capsys, args, expected):
    _, evaluation = run
    args = [a.replace("EVAL", str(evaluation)).replace("OUT", str(tmp_path / "o")) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_a_run_without_a_csv_log_is_one_line(run, tmp_path, capsys):
    train_dir, _ = run
    bare = tmp_path / "bare"
    shutil.copytree(train_dir / "checkpoints", bare / "checkpoints")
    assert main([f"run={bare}", f"out={tmp_path / 'o'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no csv training log" in err[0] and "logger=csv" in err[0], err


def test_the_cli_prints_what_it_wrote(run, tmp_path, capsys):
    train_dir, evaluation = run
    out = tmp_path / "ours_lite_s0"
    assert main([f"run={train_dir}", f"out={out}", f"eval={evaluation}"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"pursuit-release: wrote {out}: last.pt") and "log series" in line


def test_a_shipped_climb_reads_back_as_the_run_climbed_and_the_report_tables_it(run, tmp_path):
    """read_climb on the climb.txt pursuit-release writes gives climb()'s figures to the printed
    precision; pursuit-report --curves puts them in its climb table; a foreign file is one line."""
    from pursuit.reporting.media import climb_section
    from pursuit.reporting.tables import display_name, method_order
    from pursuit.training.climb import ClimbError, read_climb

    train_dir, evaluation = run
    out = tmp_path / "models" / "ours_lite_s0"
    release_run(train_dir, out, evaluation)
    c, back = climb(train_dir), read_climb(out / "climb.txt")
    assert back["stage"] == c["stage"] == 2 and abs(back["frames"] - c["frames"]) <= 5e3
    assert len(back["promotions"]) == len(c["promotions"]) == 1
    for p, q in zip(back["promotions"], c["promotions"], strict=True):
        assert p["stage"] == q["stage"] and p["cause"] == q["cause"] == "frame budget"
        assert abs(p["frames"] - q["frames"]) <= 5e3 and abs(p["minutes"] - q["minutes"]) <= 0.05
    # Every line as written but the header's frames per second (from the unrounded figures).
    written = (out / "climb.txt").read_text().splitlines()
    assert format_climb(back, name=out.as_posix()).splitlines()[1:] == written[1:]
    table = climb_section([tmp_path / "models"], display_name, method_order)
    row = next(line for line in table if line.startswith("| ours_lite_s0 |"))
    assert "by the budget" in row and f"{c['frames'] / 1e6:.2f} M in" in row
    (out / "climb.txt").write_text("not a climb\n")
    with pytest.raises(ClimbError, match="is not a climb"):
        read_climb(out / "climb.txt")
