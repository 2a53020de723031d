# @package _global_
# The Stage-1 regression preset of benchmarks/learning.py: OURS-LITE with the learning rate
# decaying linearly to 0.1 of its start over 14 M frames, about what 30 minutes train on one core
# here; set train.total_frames to your budget. (It once also switched the coverage term on; that
# term is now part of every learned baseline's training reward, conf/config.yaml.)
train:
  lr_schedule: linear
  total_frames: 14000000
