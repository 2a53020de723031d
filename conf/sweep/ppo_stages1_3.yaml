# @package _global_
# An Optuna search over the PPO and exploration settings on Stages 1-3 (where a preset's values may
# be chosen, docs/training.md), maximising the recent training success at the end of the run
# (train.objective). The sweep `extra`: pip install 'pursuit[sweep]'. docs/sweeps.md:
#   pursuit-train -m +sweep=ppo_stages1_3 hydra.sweep.dir=sweeps/ppo_stages1_3
# Run the same command again to resume: the study lives in <sweep dir>/study.db.
defaults:
  - override /hydra/sweeper: pursuit_optuna
  - override /hydra/sweeper/sampler: tpe
  - override /hydra/launcher: pursuit_joblib
  - _self_

hydra:
  sweeper:
    sampler:
      seed: 0  # the search is reproducible from its seed
    direction: maximize
    study_name: ppo_stages1_3
    storage: sqlite:///${hydra.sweep.dir}/study.db
    n_trials: 24
    n_jobs: 2  # trials at once (each batch of trials goes to the launcher's workers, one torch thread each)
    params:
      train.lr: tag(log, interval(1e-4, 1e-3))
      algorithm.clip_epsilon: interval(0.1, 0.3)
      algorithm.target_kl: interval(0.01, 0.1)
      model.explore_std: tag(log, interval(0.02, 0.2))
      train.num_epochs: range(2, 8)
  sweep:
    subdir: trial_${hydra.job.num}

train:
  threads: 1
  progress: false
  objective: curriculum/recent_success
  total_frames: 3000000  # one search budget per trial, about 12 minutes on one core
  curriculum:
    start_stage: 1
    final_stage: 3
logger:
  backend: csv
