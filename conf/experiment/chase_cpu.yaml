# @package _global_
# Learning where the prior loses (docs/spec.md §11; docs/results.md, "Learning where the prior
# loses"): a second, labelled experiment beside the record, not a replacement. The residual preset
# of record (paper_cpu) with four project choices, each by its written rule (docs/training.md):
# the residual starts from APF+PN+G's potential-field controller (model.prior=apf_pn_g), trains
# straight at Stage 5 against the geodesic evader (where the record's prior, GUIDANCE, captures
# 0.04 on development seed 100), half its episodes start at the prior's first sighting (chase
# starts), and a geodesic potential shapes its reward. The same preset for every learned baseline;
# only `baseline=` and `seed=` change between runs.
defaults:
  - paper_cpu

train:
  total_frames: 2500000  # the probes' budget: the development-seed figures are at it
  curriculum:
    start_stage: 5  # straight at Stage 5 from the prior (the issue's quickest signal)
    final_stage: 5
  chase_starts:
    fraction: 0.5  # half the episodes start mid-chase, half are the game as evaluated
env:
  evader_policy: geodesic
  reward:
    lambda_shape: 0.1  # lambda_dir's size: a metre of geodesic closing pays a metre of straight closing
model:
  prior: apf_pn_g
