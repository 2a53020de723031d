# @package _global_
# LOCAL-NO-GATE (SPEC §8): OURS-LITE with the reward's contribution gate removed (no CGCA).
defaults:
  - override /algorithm: ippo

baseline:
  name: local_no_gate
  profile: lite
env:
  guidance: geodesic
  credit: no_gate
