# @package _global_
# `make demo`: OURS-LITE on Stage 1 of the Stage-5 map for a few minutes of this CPU. The progress
# bar and the csv log show the training success rate rising above the untrained policy's.
defaults:
  - override /logger: csv

env:
  map: stage5
train:
  time_limit_min: 5
  curriculum:
    start_stage: 1
    final_stage: 1
