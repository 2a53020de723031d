# SPEC §9 yaw sweep: the pursuers' yaw-rate cap omega-bar, from the nominal 0.8 down to 0.2 rad/s.
name: yaw
description: pursuer yaw-rate cap swept from 0.8 down to 0.2 rad/s
parameter: yaw_rate_max
label: yaw-rate cap (rad/s)
sweep: [0.8, 0.6, 0.4, 0.3, 0.2]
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
