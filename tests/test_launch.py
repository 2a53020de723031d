"""launch/paper_{train,eval,report}: a 2 x 2 tiny grid through the real submitit_local and joblib
launchers, every job's outputs, the report, and that a second invocation launches nothing."""

import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from omegaconf import OmegaConf

REPO = Path(__file__).resolve().parent.parent
for plugin in ("hydra_plugins.hydra_joblib_launcher", "hydra_plugins.hydra_submitit_launcher"):
    if importlib.util.find_spec(plugin) is None:
        raise ImportError(f"{plugin} is missing: install the launchers extra, pip install -e '.[launchers]'")

spec = importlib.util.spec_from_file_location("paper_launch", REPO / "launch" / "paper.py")
paper = importlib.util.module_from_spec(spec)
spec.loader.exec_module(paper)

BASELINES, SEEDS = ("ours_lite", "ctde_mappo"), (0, 1)
GRID = ["--baselines", ",".join(BASELINES), "--seeds", str(len(SEEDS))]
TINY_TRAIN = ["+experiment=tiny"]  # 2 iterations of 128 frames on the 16x16x6 map, csv logger
TINY_EVAL = ["episodes=2", "seeds=1", "env.map=tiny", "env.max_steps=30", "tracker.backend=none", "threads=1"]
# Each launcher runs the whole pipeline; the costlier parts (a sweep suite, APF+PN) only on one, since
# every Hydra sweep costs a process start-up per job or worker.
SUITES = {"submitit_local": ["main"], "joblib": ["main", "delay"]}
SCRIPTED = {"submitit_local": False, "joblib": True}
LAUNCHER_CLASS = {"submitit_local": "LocalLauncher", "joblib": "JoblibLauncher"}


def paper_name(method: str) -> str:
    return {"ours_lite": "OURS-LITE", "ctde_mappo": "CTDE MAPPO", "apf_pn": "APF+PN", "apf_pn_g": "APF+PN+G",
            "guidance": "GUIDANCE", "intercept": "INTERCEPT", "apf_pn_g_lite": "APF+PN+G LITE"}[method]


def run_paper(*argv) -> int:
    return paper.main([str(a) for a in argv])


@pytest.fixture(scope="module")
def grids(tmp_path_factory):
    """The whole paper pipeline on each launcher, each under its own root."""
    roots = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("OMP_NUM_THREADS", "1")  # one thread per job: the jobs share 2 cores
        mp.setenv("WANDB_MODE", "offline")
        for launcher, suites in SUITES.items():
            root = tmp_path_factory.mktemp(launcher)
            common = [launcher, "--root", root, *GRID]
            # Two parallel training jobs; the evaluations in joblib's sequential mode (n_jobs=1 runs in
            # the sweep's own process), which saves two worker start-ups per sweep.
            extra = ["hydra.launcher.n_jobs=2"] if launcher == "joblib" else []
            assert run_paper("train", *common, *TINY_TRAIN, *extra) == 0
            extra = ["hydra.launcher.n_jobs=1"] if launcher == "joblib" else []
            scripted = [] if SCRIPTED[launcher] else ["--no-scripted"]
            suites_arg = f"--suites={','.join(suites)}"
            assert run_paper("eval", *common, suites_arg, *scripted, *TINY_EVAL, *extra) == 0
            # No rendered episodes: a Stage-5 episode per method is the costliest part and tested elsewhere.
            assert run_paper("report", launcher, "--root", root, "--n-boot", "50", "--no-episodes") == 0
            roots[launcher] = root
    return roots


@pytest.mark.parametrize("launcher", sorted(SUITES))
def test_every_training_job_went_through_the_launcher(grids, launcher):
    root = grids[launcher]
    for baseline in BASELINES:
        for seed in SEEDS:
            job = root / "train" / baseline / f"seed{seed}"
            payload = torch.load(job / "checkpoints" / "last.pt", map_location="cpu", weights_only=True)
            assert (payload["baseline"], payload["seed"], payload["iteration"]) == (baseline, seed, 2)
            losses = next(job.glob("csv/*/scalars/train/loss_objective.csv")).read_text().splitlines()
            assert len(losses) == 2, job  # one row per iteration
            hydra_cfg = OmegaConf.load(job / ".hydra" / "hydra.yaml").hydra
            assert hydra_cfg.launcher._target_.endswith(LAUNCHER_CLASS[launcher])
            assert "train.resume=auto" in hydra_cfg.overrides.task
    if launcher == "submitit_local":  # submitit's own per-job logs, as on Slurm
        assert len(list((root / "train" / ".submitit").glob("*/*_log.out"))) == len(BASELINES) * len(SEEDS)


@pytest.mark.parametrize("launcher", sorted(SUITES))
def test_every_checkpoint_and_scripted_baseline_is_evaluated_on_every_suite(grids, launcher):
    root = grids[launcher]
    for suite in SUITES[launcher]:
        for baseline in BASELINES:
            for seed in SEEDS:
                run = root / "eval" / suite / baseline / f"seed{seed}"
                meta = json.loads((run / "eval_meta.json").read_text())
                trained = root / "train" / baseline / f"seed{seed}" / "checkpoints" / "last.pt"
                assert Path(meta["source"]["checkpoint"]) == trained.resolve()
                assert (meta["method"], meta["suite"], meta["episodes"]) == (baseline, suite, 2)
                assert (run / "summary.json").is_file()
        for name in paper.SCRIPTED:  # APF+PN, APF+PN+G, GUIDANCE and INTERCEPT
            scripted = root / "eval" / suite / name / "summary.json"
            assert scripted.is_file() == SCRIPTED[launcher]
            if SCRIPTED[launcher]:
                summary = json.loads(scripted.read_text())
                assert summary["meta"]["method"] == name and summary["settings"]


@pytest.mark.parametrize("launcher", sorted(SUITES))
def test_report_covers_every_method_and_training_seed(grids, launcher):
    out = grids[launcher] / "report"
    markdown = (out / "report.md").read_text()
    methods = [*BASELINES, *paper.SCRIPTED] if SCRIPTED[launcher] else list(BASELINES)
    for method in methods:
        assert f"| {paper_name(method)} | ours |" in markdown
    runs = [line for line in markdown.splitlines() if line.startswith("- main / OURS-LITE:")]
    assert len(runs) == 1 and runs[0].count("/main/ours_lite/seed") == len(SEEDS)  # seeds are the units
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(summary) == sorted(SUITES[launcher])
    assert sorted(summary["main"]) == sorted(methods)
    if "delay" in SUITES[launcher]:
        assert (out / "delay.png").is_file()


def test_a_second_invocation_launches_nothing(grids, monkeypatch, capsys):
    root = grids["joblib"]
    checkpoints = sorted((root / "train").glob("*/seed*/checkpoints/last.pt"))
    before = {p: p.stat().st_mtime_ns for p in checkpoints}

    def no_launch(*args, **kwargs):
        raise AssertionError(f"launched {args}")

    monkeypatch.setattr(paper.subprocess, "run", no_launch)
    start = time.perf_counter()
    assert run_paper("train", "joblib", "--root", root, *GRID, *TINY_TRAIN) == 0
    assert run_paper("eval", "joblib", "--root", root, *GRID, "--suites", "main,delay", *TINY_EVAL) == 0
    assert run_paper("report", "joblib", "--root", root) == 0
    assert time.perf_counter() - start < 20
    out = capsys.readouterr().out
    assert "train: 4 jobs in the grid (4 complete)" in out
    assert "eval: 18 jobs in the grid (18 complete)" in out  # (4 runs + 5 scripted) x 2 suites
    assert out.count("nothing to launch") == 2 and "nothing to do" in out
    assert {p: p.stat().st_mtime_ns for p in checkpoints} == before


def test_the_wrapper_script_skips_a_complete_grid(grids):
    wrapper = REPO / "launch" / "paper_train"
    proc = subprocess.run(
        [wrapper, "submitit_local", "--root", grids["submitit_local"], *GRID, *TINY_TRAIN],
        capture_output=True, text=True, timeout=120, env={**os.environ, "PURSUIT_PYTHON": sys.executable},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "nothing to launch" in proc.stdout


def test_only_missing_and_unfinished_jobs_are_launched(grids, tmp_path, capsys):
    root = tmp_path / "root"
    for baseline in BASELINES:  # a copy of the finished grid, to damage
        for seed in SEEDS:
            src = grids["joblib"] / "train" / baseline / f"seed{seed}" / "checkpoints"
            dst = root / "train" / baseline / f"seed{seed}" / "checkpoints"
            dst.mkdir(parents=True)
            for f in src.glob("*.pt"):
                (dst / f.name).write_bytes(f.read_bytes())
    (root / "train" / "ctde_mappo" / "seed1" / "checkpoints" / "last.pt").unlink()  # never finished
    ours = root / "train" / "ours_lite" / "seed1" / "checkpoints"
    (ours / "last.pt").write_bytes((ours / "iter_0000001.pt").read_bytes())  # killed after iteration 1
    assert run_paper("train", "joblib", "--root", root, *GRID, "--dry-run", *TINY_TRAIN) == 0
    out = capsys.readouterr().out
    assert "(2 complete, 1 new, 1 partial)" in out
    sweeps = [line for line in out.splitlines() if line.startswith("would run:")]
    # {ctde_mappo, ours_lite} x {1}: one sweep, resuming the partial run
    assert len(sweeps) == 1 and "baseline=ctde_mappo,ours_lite seed=1 train.resume=auto" in sweeps[0]
    assert "hydra/launcher=pursuit_joblib" in sweeps[0]

    assert run_paper("eval", "joblib", "--root", root, *GRID, "--suites=main", "--dry-run", *TINY_EVAL) == 0
    out = capsys.readouterr().out
    assert "skipped ctde_mappo/seed1: no checkpoint yet" in out
    assert "skipped ours_lite/seed1: training not finished (iteration 1)" in out
    sweeps = [line for line in out.splitlines() if line.startswith("would run:")]
    assert "checkpoint=ctde_mappo/seed0,ours_lite/seed0 suite=main" in sweeps[0]
    assert "baseline=apf_pn,apf_pn_g,apf_pn_g_lite,guidance,intercept suite=main" in sweeps[1]  # one sweep


@given(st.sets(st.tuples(st.integers(0, 4), st.integers(0, 5)), max_size=30))
def test_cartesian_groups_cover_exactly_the_missing_pairs(pairs):
    covered = [(a, b) for a_list, b_list in paper.cartesian_groups(pairs) for a in a_list for b in b_list]
    assert sorted(covered) == sorted(pairs)  # every pair once, nothing else
    if pairs and len({a for a, _ in pairs}) * len({b for _, b in pairs}) == len(pairs):
        assert len(paper.cartesian_groups(pairs)) == 1  # a full grid is one sweep


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["train", "nope"], "unknown launcher 'nope'"),
        (["train", "joblib", "seed=3"], "the grid sets seed itself"),
        (["train", "joblib", "--baselines", "apf_pn"], "apf_pn is scripted"),
        (["train", "joblib", "--seeds", "0,0"], "distinct seeds"),
        (["train", "joblib", "train.lrr=1"], "train.lrr"),
        (["eval", "joblib", "--suites", "mian"], "unknown suite 'mian'"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, argv, expected):
    assert run_paper(*argv, "--root", tmp_path) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expected in err[0], err


def test_an_evaluation_with_other_counts_is_refused(grids, capsys):
    code = run_paper("eval", "joblib", "--root", grids["joblib"], *GRID, "--suites", "main",
                     *[o.replace("episodes=2", "episodes=3") for o in TINY_EVAL])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "episodes is 2 there, 3 now" in err[0], err
