# @package _global_
# The preset and the game of the record of 2026-12-17 (docs/results.md), kept so that its runs can
# be repeated; the preset of record since 2026-12-21 is paper_cpu.yaml. The last block restores
# what changed on 2026-12-21: the obstacle-only LiDAR, the linear centring pull of 1/m and the
# pre_tanh residual actor (builders.LEGACY_DEFAULTS gives the same values to the checkpoints).
# One difference stays: actor and critic gradients are now clipped apart (the 2026-12-17 runs
# clipped them together), so a repeat runs this preset, not that code (commit c7c2471 is).
# The paper's experiment at CPU scale (docs/results.md): one run climbs the curriculum 1 -> 5 on
# one core and keeps training at Stage 5 until its time limit. The same preset for every learned
# baseline; only `baseline=` and `seed=` change between runs. Chosen once, before any run:
# - promotion by success is the normal path: the recent training success (sampled actions, the
#   last 200 episodes) reaching 0.75; a stage that does not get there in 1.5 M frames is left
#   anyway (the fallback), so the climb ends by 6 M frames (~42 minutes at the ~2,400 frames/s of
#   one quiet core; 68.6 minutes in the first run of record, on a loaded machine: docs/results.md);
# - a constant lr (a schedule over total_frames would decay on a clock the time limit cuts);
# - the residual actor (model.guidance_prior: the untrained policy flies the guidance at full
#   speed and learning shapes the local control around it, the paper's planner/policy split):
#   on this game the guidance alone scores 0.86 success at Stage 1 (docs/results.md), while
#   policies trained from scratch sat at 0.2-0.4 training success after 50 minutes;
# - model.init_std 0.1, by a rule set before any run with it: the largest initial std (of 1.0,
#   0.3, 0.2, 0.1 before the tanh) at which the untrained residual actor's *sampled* actions keep
#   two thirds of the guidance's greedy Stage-1 success (0.86). Sampled, 128 Stage-1 episodes:
#   1.0 -> 0.00 success (every episode a collision), 0.3 -> 0.29, 0.2 -> 0.41, 0.1 -> 0.63; at 1.0
#   training starts from a policy that never succeeds (docs/results.md);
# - algorithm.entropy_coeff 0: with the default 0.01 the entropy bonus, not the return, moved the
#   policy's std (the training entropy rose from -6.3 to -0.8 in the first 1.5 M frames of both
#   first runs with init_std 0.1), and training success fell with it from 0.6-0.8 to ~0.4 at
#   Stage 1, collisions from 0.2-0.4 to ~0.6 (docs/results.md); the residual prior and the initial
#   std are the exploration, so the bonus is off, for every baseline alike;
# - 70 minutes in all.
# The train log prints each promotion with its frame count, minutes and cause.
defaults:
  - override /logger: csv

train:
  time_limit_min: 70
  total_frames: 1000000000
  lr_schedule: constant
  threads: 1
  curriculum:
    start_stage: 1
    final_stage: 5
    promote_success: 0.75
    window: 200
    stage_frames: 1500000
model:
  guidance_prior: true
  prior_form: pre_tanh
  init_std: 0.1
algorithm:
  entropy_coeff: 0.0
  target_kl: null
env:
  lidar_sees_pursuers: false
  centring_length: 0.0
  centring_gain: 1.0
