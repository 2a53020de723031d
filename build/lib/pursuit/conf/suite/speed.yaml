# SPEC §9 speed sweep: the evader's speed, 7.0 to 10.0 m/s in steps of 0.5 (Stage-5 map and radius).
name: speed
description: evader speed swept from 7.0 to 10.0 m/s
parameter: evader_speed
label: evader speed (m/s)
sweep: [7.0, 7.5, 8.0, 8.5, 9.0, 9.5, 10.0]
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
