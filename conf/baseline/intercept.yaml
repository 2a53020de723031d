# @package _global_
# INTERCEPT (a project addition, not in the paper): GUIDANCE's geodesic guidance and braking with
# proportional-navigation lead on the target while it is seen or remembered
# (pursuit/baselines/intercept.py), on the 50-D OURS-LITE observation. The prior of
# `model.prior=intercept`. Nothing to train: `pursuit-eval baseline=intercept`.
baseline:
  name: intercept
  profile: lite
env:
  guidance: geodesic
