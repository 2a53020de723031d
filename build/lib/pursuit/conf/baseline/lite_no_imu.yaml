# @package _global_
# An ablation defined by config only: OURS-LITE without the IMU block (sin/cos yaw, yaw rate),
# 47-D. `blocks` replaces the named profile with an explicit block list (pursuit/env/layout.py).
defaults:
  - override /algorithm: ippo

baseline:
  name: lite_no_imu
  blocks: [lidar, target_dp, target_dv, self_v, self_a, guidance, agent_id, mode, delay]
env:
  guidance: geodesic
  credit: cgca
