# @package _global_
# APF+PN+G LITE (a project addition, not in the paper): APF+PN+G's potential-field controller on
# the 50-D OURS-LITE observation (no teammate block, so no teammate repulsion), braked on the LiDAR
# as GUIDANCE is (pursuit/baselines/apf_pn_prior.py). The prior of `model.prior=apf_pn_g` for
# OURS-LITE. Nothing to train: `pursuit-eval baseline=apf_pn_g_lite`.
baseline:
  name: apf_pn_g_lite
  profile: lite
env:
  guidance: geodesic
