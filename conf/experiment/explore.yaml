# @package _global_
# OURS-LITE plus an exploration bonus: NOT the paper's reward (SPEC §6 pays nothing beyond 80 m of
# the evader, so nothing in it rewards search). Each pursuer earns 10x the explored-space ratio its
# own coverage adds, and the shield counts once per approach to an obstacle, not on every step
# within 3 m. Measured on Stage 1 (docs/training.md): greedy success 0.77 and 0.90 after 30 minutes
# on 2 cores (seeds 0, 1, with train.lr_schedule=linear), against 0.45-0.62 with SPEC's reward.
env:
  shield_event: entry
  reward:
    lambda_explore: 10.0
