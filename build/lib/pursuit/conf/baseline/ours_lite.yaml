# @package _global_
# OURS-LITE (SPEC §8): 50-D actor observation, geodesic guidance, CGCA credit, IPPO.
defaults:
  - override /algorithm: ippo

baseline:
  name: ours_lite
  profile: lite
env:
  guidance: geodesic
  credit: cgca
