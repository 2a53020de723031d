# @package _global_
# A seconds-long run on the 16x16x6 test map: for tests and smoke checks, not for results.
defaults:
  - override /logger: csv

env:
  map: tiny
  max_steps: 100
train:
  num_envs: 8
  rollout_steps: 16
  total_frames: 256
  num_epochs: 2
  minibatch_size: 64
  checkpoint_every: 1
  progress: false
  curriculum:
    start_stage: 1
    final_stage: 2
    window: 4
model:
  actor_cells: [32, 32]
  critic_cells: [32, 32]
