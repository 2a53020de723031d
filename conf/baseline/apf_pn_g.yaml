# @package _global_
# APF+PN+G (a project addition, SPEC §8): APF+PN's controller following the geodesic guidance
# between sightings, a stronger scripted reference than the paper's local APF+PN. It is what
# the 2026-12-17 record called APF+PN. Nothing to train: `pursuit-eval baseline=apf_pn_g`.
baseline:
  name: apf_pn_g
  profile: full
env:
  guidance: geodesic
