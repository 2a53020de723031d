# The evader suite (a project addition, SPEC §9 since 2026-12-21): the Stage-5 game against the
# repulsive evader (the protocol's default) and the geodesic one, which flees along the map's
# shortest paths (moves to the free neighbour that maximises its smallest geodesic distance to
# the pursuers). The paper leaves its evader undescribed; this suite says how much of a method's
# score belongs to that choice. Settings run one at a time: the behaviour is not a per-sub-env
# parameter.
name: evader
description: the Stage-5 game against the repulsive evader and the geodesic one
parameter: evader_policy
label: evader behaviour
sweep: [repulsive, geodesic]
episodes: 200
seeds: [0, 1, 2]
stage: 5
map: stage5
env:  # SPEC game over the policy env: 3000-step limit, the stage speed and radius
  max_steps: 3000
  evader_speed: null
  capture_radius: null
  yaw_rate_max: 0.8
  evader_policy: null  # set by the sweep
  crash_terminates: true
  collision: shield  # the paper's collision term (docs/spec.md §2), whatever the policy trained on
  shield_distance: 2.2
