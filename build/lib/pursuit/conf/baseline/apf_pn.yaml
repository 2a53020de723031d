# @package _global_
# APF+PN (SPEC §8): the scripted controller of pursuit/baselines/apf_pn.py, on the full 83-D
# observation with geodesic guidance. Nothing to train: `pursuit-eval baseline=apf_pn`.
baseline:
  name: apf_pn
  profile: full
env:
  guidance: geodesic
