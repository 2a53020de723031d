# @package _global_
# APF+PN (SPEC §8): the scripted controller of pursuit/baselines/apf_pn.py on the full 83-D
# observation, attracted along the straight line to its goal between sightings: the paper's
# "fundamentally local" controller, the row of record since 2026-12-21. The same controller on
# the geodesic guidance is APF+PN+G (`baseline=apf_pn_g`). Nothing to train: `pursuit-eval baseline=apf_pn`.
baseline:
  name: apf_pn
  profile: full
env:
  guidance: euclidean
