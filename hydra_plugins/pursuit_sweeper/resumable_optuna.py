"""`hydra/sweeper=pursuit_optuna`: hydra-optuna-sweeper's sweeper with two changes a long search
needs (docs/sweeps.md):

- **It resumes.** With a `storage` (the sweep configs put a SQLite file in the sweep dir) and a
  `study_name`, a sweep started again with the same command counts the study's completed trials
  and runs only the rest of `n_trials`; the trials a killed sweep left running are marked failed.
  The plugin's own sweeper would run `n_trials` more on every start.
- **A failed trial does not stop the search.** A trial whose job raised, or whose objective is not
  a finite number (a diverged run), is recorded with `failed_value` (below any real objective of
  a maximised success rate) and a warning; the plugin's own sweeper stops the whole sweep there.

Everything else (samplers, search-space syntax, the launcher, `optimization_results.yaml`) is the
plugin's, unchanged: this class wraps it rather than copying its loop.
"""


# No `from __future__ import annotations`: Hydra imports plugin modules without entering them in
# sys.modules first, and a dataclass with string annotations looks its module up there.
import logging
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobStatus
from hydra_plugins.hydra_optuna_sweeper.config import OptunaSweeperConf
from hydra_plugins.hydra_optuna_sweeper.optuna_sweeper import OptunaSweeper

from pursuit.study_storage import open_storage  # retries a creation race (two processes, one new file)

# optuna 2.10's storage models emit SQLAlchemy 1.4's 2.0-migration notice (a DeprecationWarning) on
# import. Hydra's plugin scanner records any warning a plugin's import raises and prints it as a
# line on every command, which broke the one-line errors (tests/test_train.py) whenever no earlier
# import in the process had already shown it.
with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    import optuna

log = logging.getLogger(__name__)


@dataclass
class ResumableOptunaSweeperConf(OptunaSweeperConf):
    _target_: str = "hydra_plugins.pursuit_sweeper.resumable_optuna.ResumableOptunaSweeper"
    # The objective recorded for a trial that failed or diverged: lower than any success rate, so
    # a maximising search moves away from it. Set it beyond your objective's range for another one.
    failed_value: float = -1.0


ConfigStore.instance().store(group="hydra/sweeper", name="pursuit_optuna", node=ResumableOptunaSweeperConf,
                             provider="pursuit")


class ResumableOptunaSweeper(OptunaSweeper):
    def __init__(self, failed_value: float = -1.0, **kwargs) -> None:
        super().__init__(**kwargs)
        self.failed_value = float(failed_value)

    def setup(self, *, hydra_context, task_function, config) -> None:
        super().setup(hydra_context=hydra_context, task_function=task_function, config=config)
        self.sweep_dir = Path(config.hydra.sweep.dir)
        launcher = self.sweeper.launcher
        launch = launcher.launch

        def launch_tolerating_failures(job_overrides, initial_job_idx):
            returns = launch(job_overrides, initial_job_idx)
            for number, ret in enumerate(returns, start=initial_job_idx):
                value = ret._return_value if ret.status == JobStatus.COMPLETED else None
                if isinstance(value, int | float) and math.isfinite(value):
                    continue
                why = repr(ret._return_value) if ret.status != JobStatus.COMPLETED else f"objective {value!r}"
                log.warning(f"trial {number} failed ({why[:200]}); recorded as {self.failed_value}")
                ret.status = JobStatus.COMPLETED
                ret.return_value = self.failed_value
            return returns

        launcher.launch = launch_tolerating_failures

    def sweep(self, arguments):
        impl = self.sweeper
        if impl.storage and str(impl.storage).startswith("sqlite:///"):
            # SQLite makes the file, not its folder; the launcher makes the sweep dir only later.
            Path(str(impl.storage)[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
        if impl.storage and impl.study_name:
            try:
                study = optuna.load_study(study_name=impl.study_name, storage=open_storage(impl.storage))
            except KeyError:  # no such study yet: a first start
                study = None
            if study is not None:
                done = 0
                for trial in study.get_trials(deepcopy=False):
                    if trial.state == optuna.trial.TrialState.RUNNING:  # its sweep was killed
                        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
                    elif trial.state == optuna.trial.TrialState.COMPLETE:
                        done += 1
                impl.n_trials = max(0, impl.n_trials - done)
                log.info(f"resuming study {impl.study_name}: {done} trials done, {impl.n_trials} to go")
                impl.job_idx = len(study.trials)  # new trials' job folders follow the old ones
        return super().sweep(arguments)
