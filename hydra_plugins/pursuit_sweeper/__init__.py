"""pursuit's Hydra sweeper, `hydra/sweeper=pursuit_optuna` (the `sweep` extra): Optuna's sweeper,
resumable and tolerant of failed trials. Hydra finds sweepers only in the `hydra_plugins` package,
so it lives here rather than in `pursuit/`."""
