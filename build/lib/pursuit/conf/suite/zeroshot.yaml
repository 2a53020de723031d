# SPEC §9 zero-shot transfer: the five unseen urban-canyon maps, densities 0.08 to 0.24, with
# Stage-5 evader speed and capture radius.
name: zeroshot
description: the five urban-canyon maps never seen in training, densities 0.08 to 0.24
parameter: map
label: urban-canyon density
sweep: [canyon_0.08, canyon_0.12, canyon_0.16, canyon_0.20, canyon_0.24]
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
