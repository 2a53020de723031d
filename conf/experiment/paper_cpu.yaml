# @package _global_
# The paper's experiment at CPU scale (docs/results.md), the preset of record since 2026-12-21:
# one run climbs the curriculum 1 -> 5 on one core and keeps training at Stage 5 until the frame
# budget. The same preset for every learned baseline; only `baseline=` and `seed=` change between
# runs. Each value is chosen once, by a rule written down in docs/training.md ("The preset's
# values and their rules"), never on the record's seeds. The train log prints each promotion with
# its frame count, minutes and cause.
defaults:
  - override /logger: csv
  - override /model: gru  # the paper's recurrent actor: it climbs within the budget (docs/training.md)

train:
  time_limit_min: 0
  total_frames: 8000000
  lr_schedule: constant  # 3e-4, torchrl's recipe; adaptive scored lower at Stage 5 (docs/training.md)
  threads: 1
  curriculum:
    start_stage: 1
    final_stage: 5
    promote_success: 0.75
    window: 200
    stage_frames: 1500000
env:
  reward:
    lambda_explore: 0.0
model:
  guidance_prior: true
  prior_form: action
  residual_scale: 1.0
  explore_std: 0.02  # the greedy score fell with the std at Stage 5 (docs/training.md)
  # The prior brakes (model.prior_brake, the default since 2026-12-22); the residual acts inside
  # its braking, so it cannot undo it (docs/training.md, notes/2026-12-22-braking.md).
  brake_residual: true
algorithm:
  entropy_coeff: 0.0
  target_kl: 0.03
  # torchrl's recipe value. 0.9986 (GUIDANCE's median chase as the horizon) was in the preset for
  # an afternoon and left it on the development seeds over four run pairs, mean -0.014 (docs/training.md,
  # notes/2026-12-22-three-seeds.md); said here so that no one reads the default as unexamined.
  gamma: 0.99
