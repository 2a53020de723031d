# pursuit-eval: evaluate a checkpoint (checkpoint=PATH) or a scripted baseline (baseline=apf_pn) on a
# suite of SPEC §9 (suite=main|speed|yaw|noise|delay|zeroshot). Schema: pursuit/evaluation/config.py.
# Quick run: pursuit-eval baseline=apf_pn suite=speed episodes=20 seeds=1
defaults:
  - pursuit_eval_schema
  - suite: main
  - baseline: null  # baseline=apf_pn selects conf/baseline/apf_pn.yaml
  - _self_

checkpoint: null
method: null
episodes: null
seeds: null
deterministic: true
device: cpu
threads: 1  # torch intra-op threads (1: the env step is many small ops); 0 = torch's default
seed_offset: 10000
compact: true  # move the running episodes to a smaller env once half the batch has ended (docs/evaluation.md)

tracker:
  backend: wandb
  project: pursuit
  offline: true
  job_type: eval

stats:
  n_boot: 2000
  confidence: 0.95
  ci: stratified
  std_ddof: 0
  rng_seed: 0

hydra:
  run:
    # Rerunning with the same dir resumes: finished settings are skipped.
    dir: outputs/eval/${suite.name}/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/eval/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    name: pursuit-eval
    chdir: false
