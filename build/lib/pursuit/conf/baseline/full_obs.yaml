# @package _global_
# FULL OBS (SPEC §8): all 83 actor channels, including the team-coupled blocks; otherwise OURS-LITE.
defaults:
  - override /algorithm: ippo

baseline:
  name: full_obs
  profile: full
env:
  guidance: geodesic
  credit: cgca
