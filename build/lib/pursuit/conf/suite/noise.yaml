# SPEC §9 noise sweep: Gaussian noise sigma on the normalised continuous observation channels
# (never the one-hot ID or the binary mode).
name: noise
description: Gaussian observation noise on the continuous channels, sigma 0 to 0.20
parameter: noise_sigma
label: observation noise sigma
sweep: [0.0, 0.05, 0.10, 0.15, 0.20]
episodes: 200
seeds: [0, 1, 2]
stage: 5
map: stage5
env:  # SPEC game over the policy env: 3000-step limit, the stage speed and radius
  max_steps: 3000
  evader_speed: null
  capture_radius: null
  yaw_rate_max: 0.8
  evader_policy: repulsive
  crash_terminates: true
  collision: shield  # the paper's collision term (docs/spec.md §2), whatever the policy trained on
  shield_distance: 2.2
