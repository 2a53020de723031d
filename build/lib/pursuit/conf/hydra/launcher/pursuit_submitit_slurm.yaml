# Slurm through submitit (hydra-submitit-launcher, the `launchers` extra): one job array per sweep,
# one array task per job. Launch from a login node on the shared file system, with the repo's venv
# active. Every field of the plugin (qos, account, constraint, gres, exclude, ...):
#   pursuit-train hydra/launcher=pursuit_submitit_slurm --cfg hydra -p hydra.launcher
# Typical overrides (docs/scaling.md):
#   hydra.launcher.partition=gpu hydra.launcher.account=myproj hydra.launcher.timeout_min=720
defaults:
  - submitit_slurm
  - _self_

# sbatch --partition; null uses the cluster's default partition. Most clusters need a GPU one here.
partition: null
# sbatch --gpus-per-node: one GPU per training or evaluation job (run the jobs with device=cuda).
gpus_per_node: 1
# sbatch --cpus-per-task: the trainer is one Python process with train.threads torch threads, so a
# few cores cover it; more help only the table precompute of a new map (cached afterwards).
cpus_per_task: 4
# sbatch --mem, in GB: default training stays under 4 GiB resident (SPEC §10); 16 leaves headroom
# for larger train.num_envs.
mem_gb: 16
# sbatch --time, in minutes. A job killed at the limit is requeued up to max_num_timeout times by
# submitit; launch/paper_train passes train.resume=auto, so the requeued job continues from its last
# checkpoint (without that override it would restart from scratch in the same folder).
timeout_min: 720
max_num_timeout: 3
# At most this many array tasks run at once (sbatch --array=...%N).
array_parallelism: 64
# Shell lines run in the batch script before the job, e.g. ["source .venv/bin/activate",
# "export OMP_NUM_THREADS=1"]; null runs nothing.
setup: null
