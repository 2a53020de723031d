# @package _global_
# `make demo`: OURS-LITE on Stage 1 of the Stage-5 map for 3 minutes of this CPU, with the model
# and reward of the paper preset (the residual actor over the guidance at its initial std, the
# coverage term). The
# progress bar counts the time budget; the csv log shows the training success rate.
defaults:
  - override /logger: csv

env:
  map: stage5
model:
  guidance_prior: true
  init_std: 0.1
train:
  time_limit_min: 3
  curriculum:
    start_stage: 1
    final_stage: 1
