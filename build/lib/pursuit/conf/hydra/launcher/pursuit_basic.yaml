# Hydra's BasicLauncher: the jobs of a multirun one after another, in this process. The default.
#   pursuit-train -m hydra/launcher=pursuit_basic baseline=ours_lite,full_obs seed=0,1,2
# Why a pursuit_ prefix: a file named like a plugin's own config (basic, joblib, submitit_local,
# submitit_slurm) shadows it, and Hydra 1.3 then prints a deprecation warning in every job
# ("validated against ConfigStore schema with the same name"). Extending the plugin's config under
# another name keeps its schema (typos fail) without the warning.
defaults:
  - basic
  - _self_
