# Parallel jobs on this machine, in joblib's loky worker processes (hydra-joblib-launcher, the
# `launchers` extra). Workers are fresh processes (not forks), so CUDA is safe in them; a worker
# runs several jobs in turn and imports torch once.
#   pursuit-train -m hydra/launcher=pursuit_joblib hydra.launcher.n_jobs=8 baseline=... seed=...
# Every plugin field: pursuit-train hydra/launcher=pursuit_joblib --cfg hydra -p hydra.launcher
defaults:
  - joblib
  - _self_

# Jobs at once. Project choice: 4, a laptop's cores or a handful of small PPO runs sharing one GPU
# (each job uses train.threads=1 torch thread; -1 means one job per CPU core). Raise it on a big
# workstation: on one GPU, jobs are bounded by GPU memory and by the CPU time each job's Python loop
# needs, not by cores alone.
n_jobs: 4
