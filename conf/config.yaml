# Root config of `pursuit-train`. The schema (pursuit/config/schema.py) fixes every key and type; the
# groups below pick values. A baseline (conf/baseline/) composes an observation profile, a guidance
# mode, a credit mode and an algorithm, so the baseline is chosen last and may override the others.
defaults:
  - pursuit_schema
  - algorithm: ippo
  - model: mlp
  - logger: wandb
  - baseline: ours_lite
  - _self_

seed: 0
device: cpu
env:
  reward:
    # The coverage term of every learned baseline's training reward (docs/spec.md §6, a project
    # choice): the same weight for all, so comparisons stay factorised. 0 is the paper's equation.
    lambda_explore: 10.0
logger:
  group: ${baseline.name}  # runs are grouped by baseline ...
  name: ${baseline.name}_s${seed}  # ... and named by baseline and seed

hydra:
  run:
    dir: outputs/train/${baseline.name}_s${seed}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${baseline.name}_s${seed}
  job:
    chdir: false
