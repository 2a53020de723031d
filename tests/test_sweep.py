"""Hyper-parameter search the Hydra way: `hydra/sweeper=pursuit_optuna` resumes a killed sweep with the
same command, records a failed trial instead of stopping, and `pursuit-sweep` reports the trials."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna", reason="the sweep extra: pip install -e '.[sweep]'")
pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="the sweep extra")

BIN = Path(sys.executable).parent
TINY_SWEEP = ["+sweep=ppo_stages1_3", "+experiment=tiny", "train.total_frames=256", "train.num_envs=4",
              "train.rollout_steps=32", "train.minibatch_size=64", "hydra.sweeper.n_jobs=1",
              "hydra.launcher.n_jobs=1"]


def env():
    return {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline"}


def trials(sweep_dir: Path, state: str = "COMPLETE") -> list:
    db = sweep_dir / "study.db"
    # Not before the sweep has made its tables and started a trial: opening a new file here would
    # race the sweep's own schema creation (the sweeper survives that, see the test below; the
    # poll should not be what is tested).
    if not db.is_file() or not any(sweep_dir.glob("trial_*")):
        return []
    try:
        study = optuna.load_study(study_name="ppo_stages1_3", storage=f"sqlite:///{db}")
    except Exception:  # noqa: BLE001 - created but not yet written
        return []
    return [t for t in study.get_trials(deepcopy=False) if t.state.name == state]


def test_a_killed_sweep_resumes_with_the_same_command(tmp_path):
    sweep_dir = tmp_path / "sweep"
    command = [str(BIN / "pursuit-train"), "-m", *TINY_SWEEP, "hydra.sweeper.n_trials=2",
               f"hydra.sweep.dir={sweep_dir}"]
    first = subprocess.Popen(command, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             start_new_session=True, text=True)
    deadline = time.time() + 300
    while not trials(sweep_dir) and first.poll() is None and time.time() < deadline:
        time.sleep(0.5)
    assert first.poll() is None, "the sweep ended before it could be killed: " + first.stderr.read()[-2000:]
    os.killpg(first.pid, signal.SIGKILL)  # the sweep and its joblib workers, after the first trial
    first.wait()
    assert len(trials(sweep_dir)) == 1
    again = subprocess.run(command, env=env(), capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "resuming study ppo_stages1_3: 1 trials done, 1 to go" in again.stdout + again.stderr
    assert len(trials(sweep_dir)) == 2
    assert (sweep_dir / "optimization_results.yaml").is_file()
    # each trial's run dir says which number it returned
    assert sorted(p.parent.name for p in sweep_dir.glob("trial_*/objective.json"))[:1] == ["trial_0"]


def test_the_storage_is_opened_even_when_another_process_wins_its_creation(tmp_path, monkeypatch):
    """Two processes opening one new SQLite study file both run the schema migration; the slower
    one's version row collides (sqlite3.IntegrityError, the failure a sweep met beside a reader)
    and Optuna does not retry it. `open_storage`, which the sweeper and the reader use, does."""
    from sqlalchemy.exc import IntegrityError

    from hydra_plugins.pursuit_sweeper import resumable_optuna
    from pursuit.reporting.sweep import load_trials

    url = f"sqlite:///{tmp_path / 'study.db'}"
    real, calls = optuna.storages.RDBStorage, []

    class LosesTheFirstRace(real):  # a subclass, so that Optuna's own isinstance checks still pass
        def __init__(self, *args, **kwargs):
            calls.append(args)
            super().__init__(*args, **kwargs)  # the other process's tables, made
            if len(calls) == 1:
                raise IntegrityError("INSERT INTO alembic_version", {}, Exception("UNIQUE constraint failed"))

    monkeypatch.setattr(optuna.storages, "RDBStorage", LosesTheFirstRace)
    storage = resumable_optuna.open_storage(url)
    assert len(calls) == 2 and isinstance(storage, real) and storage.get_all_study_summaries() == []
    monkeypatch.setattr(optuna.storages, "RDBStorage", lambda *a, **k: (_ for _ in ()).throw(
        IntegrityError("x", {}, Exception("always"))))
    with pytest.raises(IntegrityError):  # not forever
        resumable_optuna.open_storage(url, attempts=3)
    # the reader (pursuit-sweep) on a study file whose first open loses the race: it opens the
    # storage once, through the same retries, and reads the study
    monkeypatch.setattr(optuna.storages, "RDBStorage", real)
    optuna.create_study(study_name="race", storage=url, direction="maximize").enqueue_trial({"x": 1.0})
    monkeypatch.setattr(optuna.storages, "RDBStorage", LosesTheFirstRace)
    calls.clear()
    name, trials = load_trials(tmp_path)
    assert (name, [t["state"] for t in trials]) == ("race", ["WAITING"]) and len(calls) == 2


def test_a_failing_trial_is_recorded_and_the_sweep_goes_on_then_the_report_reads_it(tmp_path):
    sweep_dir = tmp_path / "sweep"
    # train.lr=5 is refused by the config (above its bound): every trial of this search fails
    proc = subprocess.run([str(BIN / "pursuit-train"), "-m", *TINY_SWEEP, "hydra.sweeper.n_trials=2",
                           "hydra.sweeper.params={train.lr: 'choice(5.0, 6.0)'}",
                           f"hydra.sweep.dir={sweep_dir}"],
                          env=env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    done = trials(sweep_dir)
    assert len(done) == 2 and {t.value for t in done} == {-1.0}
    assert "recorded as -1.0" in proc.stdout + proc.stderr
    report = subprocess.run([str(BIN / "pursuit-sweep"), str(sweep_dir)], capture_output=True, text=True,
                            timeout=120)
    assert report.returncode == 0, report.stderr
    text = (sweep_dir / "sweep_report" / "sweep.md").read_text()
    assert "2 completed trials of 2" in text and "| -1.0000 |" in text and "`train.lr`" in text
    assert (sweep_dir / "sweep_report" / "sweep.png").stat().st_size > 1000


def test_a_folder_without_a_study_is_one_line(tmp_path):
    proc = subprocess.run([str(BIN / "pursuit-sweep"), str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "holds no study.db" in lines[0]


def test_without_the_extra_a_search_is_one_line_naming_it(tmp_path):
    """optuna missing (a stand-in package that fails to import): one line naming the extra."""
    fake = tmp_path / "fake"
    (fake / "optuna").mkdir(parents=True)
    (fake / "optuna" / "__init__.py").write_text("raise ImportError('optuna is not installed')\n")
    proc = subprocess.run([str(BIN / "pursuit-train"), "-m", "+sweep=ppo_stages1_3", "+experiment=tiny",
                           f"hydra.sweep.dir={tmp_path / 'sweep'}"],
                          env={**env(), "PYTHONPATH": str(fake)}, capture_output=True, text=True, timeout=120)
    lines = [line for line in proc.stderr.strip().splitlines() if line.startswith("pursuit-train")]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
    assert "pip install 'pursuit[sweep]'" in lines[0]
