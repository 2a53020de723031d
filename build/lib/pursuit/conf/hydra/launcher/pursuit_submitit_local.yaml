# The submitit launcher's local executor (hydra-submitit-launcher, the `launchers` extra): every job
# is pickled, submitted and run in its own process exactly as on Slurm, with submitit's logs in
# <sweep dir>/.submitit/<job id>/. For checking a Slurm setup on a workstation; it starts all jobs
# of a sweep at once (no queue), so use pursuit_joblib for real local runs.
#   pursuit-train -m hydra/launcher=pursuit_submitit_local baseline=... seed=...
defaults:
  - submitit_local
  - _self_

timeout_min: 1440  # per job; submitit kills a job after this many minutes
# GPUs per job: sets CUDA_VISIBLE_DEVICES=0..n-1 for every job (submitit does not spread jobs over
# GPUs); 0 hides all GPUs (then run with device=cpu).
gpus_per_node: 0
