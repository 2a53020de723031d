# @package _global_
# OURS-LITE plus an exploration bonus: NOT the paper's reward (SPEC §6 pays nothing beyond 80 m of
# the evader, so nothing in it rewards search). Each pursuer earns 10x the explored-space ratio its
# own coverage adds, and the shield counts once per approach to an obstacle, not on every step
# within 3 m. The learning rate decays linearly to 0.1 of its start over 14 M frames, about what
# 30 minutes on this 2-core CPU trains (benchmarks/learning.py); set train.total_frames to your
# budget. Measured on Stage 1 (docs/training.md), 30 minutes on 2 cores: greedy success
# 0.765-0.900 over 8 seeds (mean 0.846; >= 0.8 on 7 of 8), against 0.445-0.615 with SPEC's reward.
env:
  shield_event: entry
  reward:
    lambda_explore: 10.0
train:
  lr_schedule: linear
  total_frames: 14000000
