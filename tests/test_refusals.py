"""Nothing wrong runs silently, round 4: names that stay inside their folder, non-finite weights
refused wherever a checkpoint loads, the last tracebacks as one line, and what was accepted and
silently wrong. Every command runs in-process (one interpreter start-up for all)."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pursuit.names import UnsafeNameError, inside, plain_name
from tests.test_bad_input import _in_process, one_line
from tests.test_export import save_untrained_checkpoint

TINY = ["+experiment=tiny", "logger=csv", "train.progress=false"]
EVAL = ["baseline=apf_pn", "episodes=1", "seeds=1", "env.map=tiny", "env.max_steps=20",
        "tracker.backend=none"]


def train_main_rc(monkeypatch, argv) -> int:
    from pursuit.training.train import main

    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    return _in_process(main, argv, monkeypatch, "pursuit-train") or 0


def refused(capsys, rc: int, *fragments: str) -> str:
    line = one_line(capsys.readouterr().err)
    assert rc == 2, (rc, line)
    for fragment in fragments:
        assert fragment in line, line
    return line


# ----- names that become paths ------------------------------------------------------------
@pytest.mark.parametrize("name", ["../x", "a/b", "..", "a\\b", "a b", "", "x" * 200, "a;b", "~root", "/abs"])
def test_a_name_with_a_separator_dots_or_an_odd_character_is_refused(name):
    with pytest.raises(UnsafeNameError, match="is not a plain name"):
        plain_name(name, "logger.name")


@pytest.mark.parametrize("name", ["ours_lite_s0", "evader_speed=7.5", "canyon_0.08", "noise_sigma=1e-05",
                                  "nominal", "evader_policy=geodesic", "apf_pn_g"])
def test_the_projects_own_names_are_plain(name):
    assert plain_name(name, "k") == name


def test_a_composed_path_that_leaves_its_folder_is_refused(tmp_path):
    assert inside(tmp_path / "a" / "b.png", tmp_path, "x") == tmp_path / "a" / "b.png"
    with pytest.raises(UnsafeNameError, match="outside"):
        inside(tmp_path / "a" / ".." / ".." / "b.png", tmp_path, "suite '../b'")


def test_a_logger_name_cannot_write_outside_the_run_folder(tmp_path, monkeypatch, capsys):
    """It wrote its csv log three folders up, outside RUN."""
    run = tmp_path / "RUN"
    rc = train_main_rc(monkeypatch, [*TINY, "logger.name=../../../escaped", f"hydra.run.dir={run}/a/b"])
    refused(capsys, rc, "logger.name='../../../escaped' is not a plain name")
    assert not (tmp_path / "escaped").exists() and not any(tmp_path.rglob("*.csv"))


def test_a_baseline_name_cannot_make_a_folder_above_the_run(tmp_path, monkeypatch, capsys):
    """With the default run dir (outputs/train/<baseline.name>_s0/...) it made a folder at the root."""
    monkeypatch.chdir(tmp_path)
    rc = train_main_rc(monkeypatch, [*TINY, "baseline.name=../../../x"])
    refused(capsys, rc, "baseline.name")
    assert not (tmp_path / "outputs").exists() and not (tmp_path / "x_s0").exists()


def test_the_composed_config_checks_every_name():
    import pursuit.config.checks as checks
    from tests.test_bad_input import make

    for override in ("logger.name=a b", "baseline.name=x/y"):
        with pytest.raises(UnsafeNameError):
            checks.validate(make("+experiment=tiny", override))


@pytest.mark.parametrize("arg", ["method=../../m", "suite.name=../../s", "suite=../../s"])
def test_eval_names_stay_inside_the_run_folder(arg, tmp_path, monkeypatch, capsys):
    from pursuit.evaluation.eval import run_app

    monkeypatch.chdir(tmp_path)
    rc = run_app([*EVAL, "tracker.backend=csv", arg])
    refused(capsys, rc, "not a plain name")
    assert not any(tmp_path.parent.glob("m*")) and not (tmp_path / "outputs").exists()


def test_a_checkpoint_whose_baseline_name_is_a_path_is_refused(tmp_path):
    from pursuit.evaluation.policies import checkpoint_source

    save_untrained_checkpoint(tmp_path, "baseline.name=../../evil")
    with pytest.raises(UnsafeNameError, match="baseline.name='../../evil'"):
        checkpoint_source(str(tmp_path))


def test_a_tracker_name_stays_in_its_folder(tmp_path):
    from omegaconf import OmegaConf

    from pursuit.evaluation.config import TrackerConfig
    from pursuit.evaluation.tracker import Tracker

    with pytest.raises(UnsafeNameError):
        Tracker(OmegaConf.structured(TrackerConfig(backend="csv")), tmp_path, "../../out", {})
    assert not (tmp_path.parent / "out").exists()


# ----- non-finite weights -----------------------------------------------------------------
@pytest.fixture(scope="module")
def nan_run(tmp_path_factory) -> Path:
    """A run folder whose last.pt has a valid digest over a NaN bias (the digest recomputed)."""
    from pursuit.training.checkpoint import load_checkpoint, save_checkpoint

    run = tmp_path_factory.mktemp("nan_run")
    last = save_untrained_checkpoint(run, "model.actor_cells=[16]")
    payload = load_checkpoint(last)
    bias = [k for k in payload["policy"] if k.endswith("bias")][-1]
    payload["policy"][bias] = torch.full_like(payload["policy"][bias], float("nan"))
    save_checkpoint(payload, last.parent, 1, periodic=False)
    return run


def test_non_finite_weights_are_refused_on_load_naming_the_tensor(nan_run):
    from pursuit.training.checkpoint import CheckpointError, load_checkpoint

    with pytest.raises(CheckpointError) as info:
        load_checkpoint(nan_run / "checkpoints" / "last.pt")
    line = one_line(str(info.value))
    assert "non-finite weights" in line and "policy['" in line and "bias" in line and "NaN" in line


def test_eval_render_export_and_release_refuse_nan_weights(nan_run, tmp_path, monkeypatch, capsys):
    """eval reported timeouts as results, render rendered it, export exited 0 with 'nan'."""
    from pursuit.evaluation.eval import main as eval_main
    from pursuit.reporting.render import main as render_main
    from pursuit.training.export import main as export_main
    from pursuit.training.release import main as release_main

    commands = {
        "pursuit-eval": (eval_main, [f"checkpoint={nan_run}", "episodes=1", "seeds=1", "tracker.backend=none",
                                     f"hydra.run.dir={tmp_path / 'eval'}"]),
        "pursuit-render": (render_main, [f"checkpoint={nan_run}", "map=tiny", "tracker.backend=none",
                                         f"out={tmp_path / 'render'}"]),
        "pursuit-export": (export_main, [f"checkpoint={nan_run}", f"out={tmp_path / 'export'}"]),
        "pursuit-release": (release_main, [f"run={nan_run}", f"out={tmp_path / 'release'}"]),
    }
    for prog, (main, argv) in commands.items():
        capsys.readouterr()
        rc = _in_process(main, argv, monkeypatch, prog)
        refused(capsys, rc, "non-finite weights", "policy['")
    assert not (tmp_path / "release" / "last.pt").exists()
    assert not (tmp_path / "export" / "actor.onnx").exists()


def test_a_nan_parity_error_fails_the_export(tmp_path, monkeypatch):
    """`error > atol` is False for NaN: the export passed."""
    from pursuit.training import export

    run = tmp_path / "run"
    save_untrained_checkpoint(run, "model.actor_cells=[16]")
    real = export.check_parity
    monkeypatch.setattr(export, "check_parity",
                        lambda m, r: float("nan") if str(m).endswith(".onnx") else real(m, r))
    with pytest.raises(export.ExportError, match="onnx actions differ .* nan, not <= atol"):
        export.export_actor(run, tmp_path / "out", check_envs=1, check_steps=2)


def test_the_parity_error_keeps_a_nan_of_any_step():
    """Python's max() kept its first value against a later NaN."""
    from pursuit.training.export import check_parity

    record = {"observation": np.zeros((2, 1, 3), np.float32), "action": np.array([[[0.0]], [[np.nan]]])}
    assert np.isnan(check_parity(lambda obs: torch.zeros(1, 1), record))


# ----- the last tracebacks ----------------------------------------------------------------
@pytest.mark.parametrize("seed", ["-1", "99999999999999999999", "4294967296"])
def test_train_seeds_out_of_range_are_one_line(seed, tmp_path, monkeypatch, capsys):
    rc = train_main_rc(monkeypatch, [*TINY, f"seed={seed}", f"hydra.run.dir={tmp_path}"])
    refused(capsys, rc, "seed=")


@pytest.mark.parametrize(("arg", "fragment"), [
    ("seeds=[99999999999999999999]", "out of range"),
    ("seed_offset=-100000", "seed_offset=-100000 is out of range"),
    ("seeds=[a]", "not an integer seed"),
    ("seeds=a", "not a count or a list"),
    ("stats.confidence=1.5", "stats.confidence=1.5 must lie in (0, 1)"),
    ("stats.n_boot=0", "stats.n_boot=0 must be 1 to"),
    ("stats.n_boot=-1", "stats.n_boot=-1"),
    ("threads=-1", "threads=-1 must be 0"),
    ("+foo.bar=1", "foo is not a pursuit-eval key"),
])  # fmt: skip
def test_eval_arguments_that_raised_are_one_line(arg, fragment, tmp_path, capsys):
    from pursuit.evaluation.eval import run_app

    rc = run_app([*EVAL, arg, f"hydra.run.dir={tmp_path}"])
    refused(capsys, rc, fragment)
    assert not (tmp_path / "summary.json").exists()


def test_render_seed_out_of_range_is_one_line(tmp_path, capsys):
    from pursuit.reporting.render import main

    rc = main(["baseline=apf_pn", "map=tiny", "seed=-1", f"out={tmp_path}"])
    refused(capsys, rc, "seed=-1 is out of range")


@pytest.fixture
def eval_dirs(tmp_path) -> Path:
    from tests.test_report import write_run

    write_run(tmp_path / "runs" / "good", "apf_pn", 0, "main")
    return tmp_path / "runs"


@pytest.mark.parametrize("damage", ["not json {", "[1, 2, 3]", "{}", '{"meta": 5, "settings": "x"}',
                                    '{"method": "m", "suite": "../../x", "settings": ["nominal"]}'])
def test_a_damaged_eval_folder_is_skipped_with_one_warning(damage, eval_dirs, tmp_path, capsys):
    from pursuit.reporting.report import main

    bad = eval_dirs / "bad"
    bad.mkdir()
    (bad / "eval_meta.json").write_text(damage)
    (bad / "summary.json").write_text(damage)
    assert main([str(eval_dirs), "--out", str(tmp_path / "r"), "--n-boot", "20", "--no-episodes"]) == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(warnings) == 1 and f"skipped {bad}" in warnings[0], warnings
    assert not (tmp_path / "x.png").exists()
    assert main([str(bad), "--out", str(tmp_path / "r2")]) == 2  # nothing else: refused in one line
    assert "no finished evaluation" in capsys.readouterr().err.splitlines()[-1]


@pytest.mark.parametrize("n_boot", ["-1", "0", "a"])
def test_report_n_boot_outside_its_range_is_one_line(n_boot, eval_dirs, tmp_path, capsys):
    from pursuit.reporting.report import main

    refused(capsys, main([str(eval_dirs), "--out", str(tmp_path / "r"), "--n-boot", n_boot, "--no-episodes"]),
            "n-boot")


def test_ctrl_c_in_training_is_one_line_naming_the_checkpoint_and_the_resume(tmp_path, monkeypatch, capsys):
    """It was a 34-line KeyboardInterrupt traceback."""
    from pursuit.training import checkpoint

    real = checkpoint.save_checkpoint

    def save_then_interrupt(*args, **kwargs):
        real(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint, "save_checkpoint", save_then_interrupt)
    args = [*TINY, "train.total_frames=4096", "train.checkpoint_every=1", f"hydra.run.dir={tmp_path}"]
    capsys.readouterr()
    rc = train_main_rc(monkeypatch, args)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    last = tmp_path / "checkpoints" / "last.pt"
    assert rc == 130 and not any("Traceback" in line for line in err), err
    assert f"saved {last} (iteration 1)" in err[-1] and f"train.resume={last}" in err[-1], err
    assert "train.total_frames=4096" in err[-1] and "hydra.run.dir" not in err[-1].split("resume with:")[1]


# ----- accepted and silently wrong ----------------------------------------------------------
def test_resume_auto_over_another_seeds_checkpoints_is_refused(tmp_path, monkeypatch, capsys):
    """train.resume=auto resumes the same baseline and seed only: in a folder holding another
    seed's checkpoints it would start afresh and overwrite them, so it is one line, and the
    checkpoint is left as it was."""
    import torch

    held = tmp_path / "checkpoints" / "last.pt"
    held.parent.mkdir(parents=True)
    torch.save({"baseline": "ours_lite", "seed": 1, "iteration": 3}, held)
    before = held.read_bytes()
    rc = train_main_rc(monkeypatch, [*TINY, "baseline=ours_lite", "seed=0", "train.resume=auto",
                                     f"hydra.run.dir={tmp_path}"])
    refused(capsys, rc, "holds the checkpoints of ours_lite seed 1", "resumes ours_lite seed 0 only",
            "new folder")
    assert held.read_bytes() == before


def test_a_mistyped_objective_is_refused_before_training(tmp_path, monkeypatch, capsys):
    rc = train_main_rc(monkeypatch, [*TINY, "train.objective=bogus", f"hydra.run.dir={tmp_path}"])
    refused(capsys, rc, "train.objective='bogus' is not a metric the run logs")
    assert not (tmp_path / "checkpoints").exists() and not (tmp_path / "objective.json").exists()


def test_every_logged_metric_is_a_valid_objective(tmp_path):
    from pursuit.training.logging_utils import check_objective
    from pursuit.training.train import train
    from tests.test_bad_input import make

    metrics = train(make("+experiment=tiny", "logger=none", "train.progress=false", "train.total_frames=64",
                         "train.num_envs=2", "train.rollout_steps=32", "train.minibatch_size=64"), tmp_path)
    for key in metrics:
        check_objective(key)


def test_an_empty_run_dir_and_a_used_one_are_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    refused(capsys, train_main_rc(monkeypatch, [*TINY, "hydra.run.dir="]), "hydra.run.dir= is empty")
    assert not (tmp_path / "checkpoints").exists()
    used = tmp_path / "used"
    (used / "checkpoints").mkdir(parents=True)
    (used / "checkpoints" / "last.pt").write_bytes(b"another seed's run")
    rc = train_main_rc(monkeypatch, [*TINY, "seed=1", f"hydra.run.dir={used}"])
    refused(capsys, rc, "already holds a run's checkpoints", f"train.resume={used}", "new folder")
    assert (used / "checkpoints" / "last.pt").read_bytes() == b"another seed's run"


def test_a_resume_with_nothing_to_do_cleans_up_and_says_which_config_wins(tmp_path, monkeypatch, capsys):
    from omegaconf import OmegaConf

    from pursuit.training.train import train
    from tests.test_bad_input import make

    small = ["train.total_frames=64", "train.num_envs=2", "train.rollout_steps=32", "train.minibatch_size=64"]
    cfg = make("+experiment=tiny", "logger=none", "train.progress=false", *small)
    first = tmp_path / "first"
    train(cfg, first)
    edited = OmegaConf.to_container(cfg)
    edited["train"]["lr"] = 0.05
    (first / ".hydra").mkdir()
    (first / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(edited))
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    orphan = tmp_path / "again" / "checkpoints" / f".last.pt.{dead.pid}.abc.tmp"
    orphan.parent.mkdir(parents=True)
    orphan.write_bytes(b"half")
    capsys.readouterr()
    rc = train_main_rc(monkeypatch, ["+experiment=tiny", "logger=none", "train.progress=false", *small,
                                     f"train.resume={first}", f"hydra.run.dir={tmp_path / 'again'}"])
    err = capsys.readouterr().err
    assert rc == 0 and not orphan.exists()
    assert "differs from the checkpoint's config at train.lr" in err and "never that file" in err, err


def test_a_map_of_another_format_version_is_refused(tmp_path, capsys):
    from pursuit.world.map import main
    from pursuit.world.maps import load_map
    from pursuit.world.voxel_map import MapFormatError

    good = tmp_path / "good.npz"
    load_map("tiny").save(good)
    with np.load(good) as data:
        entries = {k: data[k] for k in data.files}
    np.savez_compressed(tmp_path / "v99.npz", **{**entries, "format_version": np.array(99)})
    with pytest.raises(MapFormatError, match="format_version 99"):
        load_map(str(tmp_path / "v99.npz"))
    refused(capsys, main(["stats", str(tmp_path / "v99.npz")]), "format_version 99")


def test_map_save_onto_a_folder_leaves_no_temp_file(tmp_path, capsys):
    from pursuit.world.map import main

    folder = tmp_path / "FOLDER"
    folder.mkdir()
    refused(capsys, main(["save", "tiny", "--out", str(folder)]), str(folder), "it is a folder, not a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["FOLDER"]


def test_pursuit_sweep_leaves_an_empty_study_file_as_it_is(tmp_path, capsys):
    pytest.importorskip("optuna")
    from pursuit.reporting.sweep import main

    (tmp_path / "study.db").write_bytes(b"")
    refused(capsys, main([str(tmp_path)]), "is empty (0 bytes), not an Optuna study")
    assert (tmp_path / "study.db").stat().st_size == 0


def test_pursuit_sweep_leaves_another_sqlite_database_as_it_is(tmp_path, capsys):
    """An SQLite file that is not an Optuna study: one line, and no Optuna table is written into it
    (opening it with Optuna's storage created them)."""
    import sqlite3

    pytest.importorskip("optuna")
    from pursuit.reporting.sweep import main

    db = tmp_path / "study.db"
    with sqlite3.connect(db) as con:
        con.execute("CREATE TABLE results (run TEXT, score REAL)")
    before = db.read_bytes()
    refused(capsys, main([str(tmp_path)]), "without Optuna's tables (its tables: results)")
    assert db.read_bytes() == before


def test_a_full_disk_names_the_file_and_says_the_disk_is_full(tmp_path, monkeypatch):
    from pursuit.cli_args import os_error_line
    from pursuit.world import cache

    def full(obj, f):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # what a write to an open file raises

    monkeypatch.setattr(cache.torch, "save", full)
    target = tmp_path / "checkpoints" / "last.pt"
    with pytest.raises(OSError) as info:
        cache.atomic_torch_save({"x": 1}, target)
    line = os_error_line(info.value)
    assert str(target) in line and "the disk is full" in line and "permission" not in line
    assert list(target.parent.iterdir()) == []


def test_the_parser_refusal_of_report_is_one_line(capsys):
    from pursuit.reporting.report import main

    refused(capsys, main(["x", "--ci", "bogus"]), "invalid choice")


def test_the_stats_of_eval_are_checked_like_the_reports():
    from pursuit.evaluation.config import EvalConfigError, check_stats

    check_stats(1, 0.5)
    for bad in [(0, 0.95), (2000, 0.0), (2000, 1.0), (2000, float("nan")), (True, 0.9)]:
        with pytest.raises(EvalConfigError):
            check_stats(*bad)


def test_json_of_the_summary_is_untouched_by_a_refusal(eval_dirs, tmp_path, capsys):
    """A refused --n-boot writes no report folder."""
    from pursuit.reporting.report import main

    assert main([str(eval_dirs), "--out", str(tmp_path / "none"), "--n-boot", "0"]) == 2
    assert not (tmp_path / "none").exists()
    json.loads((eval_dirs / "good" / "eval_meta.json").read_text())


def test_an_eval_resume_over_damaged_json_is_one_line(tmp_path, capsys):
    """pursuit-eval into a folder an earlier evaluation left: a damaged eval_meta.json, or a
    finished setting's damaged summary.json, is one line naming the file and the fix (it was a
    bare json.loads), and after the fix the evaluation runs."""
    from pursuit.evaluation.eval import run_app

    assert run_app([*EVAL, f"hydra.run.dir={tmp_path}"]) == 0
    capsys.readouterr()
    summary = next((tmp_path / "settings").glob("*/summary.json"))
    summary.write_text("{ half")
    refused(capsys, run_app([*EVAL, f"hydra.run.dir={tmp_path}"]), f"{summary} is damaged", "delete")
    meta = tmp_path / "eval_meta.json"
    meta.write_text("[1, 2]")
    refused(capsys, run_app([*EVAL, f"hydra.run.dir={tmp_path}"]), f"{meta} is damaged", "delete it")
    meta.unlink()
    summary.unlink()
    assert run_app([*EVAL, f"hydra.run.dir={tmp_path}"]) == 0
