# SPEC §9 delay sweep: actions applied 0 to 3 steps late; 5 seeds (the paper uses 4-5).
name: delay
description: action delay of 0 to 3 steps
parameter: action_delay
label: action delay (steps)
sweep: [0, 1, 2, 3]
episodes: 200
seeds: [0, 1, 2, 3, 4]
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
