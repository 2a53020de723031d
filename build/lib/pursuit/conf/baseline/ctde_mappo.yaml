# @package _global_
# CTDE MAPPO (SPEC §8): OURS-LITE's actor with a centralised critic on the 338-D state (MAPPO).
defaults:
  - override /algorithm: mappo

baseline:
  name: ctde_mappo
  profile: lite
env:
  guidance: geodesic
  credit: cgca
