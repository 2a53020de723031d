# @package _global_
# GUIDANCE (a project addition, not in the paper): the residual actor's prior alone, the command
# of pursuit/baselines/guidance.py on the 50-D OURS-LITE observation with geodesic guidance.
# Nothing to train: `pursuit-eval baseline=guidance`.
baseline:
  name: guidance
  profile: lite
env:
  guidance: geodesic
