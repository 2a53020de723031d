# @package _global_
# EUCLIDEAN (SPEC §8): OURS-LITE with straight-line guidance instead of the geodesic first leg.
defaults:
  - override /algorithm: ippo

baseline:
  name: euclidean
  profile: lite
env:
  guidance: euclidean
  credit: cgca
