# SPEC §9 main benchmark: the nominal Stage-5 game, 500 episodes per seed, 3 seeds.
name: main
description: nominal Stage-5 game (evader 9 m/s, capture radius 8 m), no perturbation
parameter: none
label: ""
sweep: [null]
episodes: 500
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
