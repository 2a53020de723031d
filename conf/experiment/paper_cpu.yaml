# @package _global_
# The paper's experiment at CPU scale (docs/results.md), the preset of record since 2026-12-21:
# one run climbs the curriculum 1 -> 5 on one core and keeps training at Stage 5 until the frame
# budget. The same preset for every learned baseline; only `baseline=` and `seed=` change between
# runs. Every value below is chosen once, by the rule beside it, never on the record's seeds
# (docs/training.md, "The preset of record", gives the measurements):
# - one frame budget, 8 M frames (976 batches of 8,192): about the median of the fourteen
#   time-limited runs of record (5.4-12.8 M frames in 70 minutes). Minutes are reported, not
#   budgeted;
# - promotion by success is the normal path: the recent training success (sampled actions, the
#   last 200 episodes) reaching 0.75; a stage that does not get there in 1.5 M frames is left
#   anyway (the fallback), so the climb ends by 6 M frames;
# - lr 3e-4 (torchrl's recipe) at the start, then adapted to the policy's KL per batch by
#   rsl_rl's rule (train.lr_schedule=adaptive, desired_kl 0.01, its default): x1.5 under half of
#   it, /1.5 over twice it. At a constant lr a Stage-5 run of this preset moved its policy by a
#   KL of 0.005 a batch (clip fraction 0.05), a sixth of what the KL bound below allows;
# - the residual actor in its action form (model.prior_form=action; SPEC §10): the mean is the
#   guidance-following command plus residual_scale * tanh(net), the net's last layer starts at
#   zero, so an untrained actor is exactly GUIDANCE (the paper's planner/policy split);
# - model.residual_scale 1.0, by a geometric rule: from any command the residual can reach zero on
#   every axis (stop, hold the heading), and from zero every action;
# - model.explore_std 0.05, constant, in action units, chosen on development spawns (evaluation
#   seed 100; docs/notes/2026-12-21-learning-can-act.md): trained straight at Stage 5 from
#   GUIDANCE for 3 M frames at a constant lr, 0.2 fell to 0.550 greedy success against GUIDANCE's
#   0.760 on the same 200 spawns (paired -0.210 [-0.300, -0.125]: the greedy policy of a run that
#   learned to fly with that noise hits the walls), 0.05 held 0.765 (+0.005 [-0.065, +0.075]); 0.1
#   was not measured. The first rule, the largest std whose sampled untrained actor keeps two thirds
#   of GUIDANCE's greedy Stage-1 success (benchmarks/prior_noise.py: 0.2), gave the 0.2 whose
#   curriculum run ended at 0.512 against 0.784 on the record's seed 0;
# - algorithm.entropy_coeff 0: the std is a constant, so an entropy bonus has nothing to move;
# - env.reward.lambda_explore 0, the paper's reward (SPEC §6): the coverage term was added for
#   policies that learned to search from scratch; the residual actor's prior searches already
#   (the frontier goals of its guidance). With the coverage weight of 10 a first run of this
#   preset raised its training return (1.8 -> 2.6-2.9 an episode) while its training success fell
#   (0.57 -> 0.52) and collisions rose, and after 1.6 M Stage-1 frames its greedy Stage-5 success
#   was 0.430 against GUIDANCE's 0.760 on the same 200 development spawns (evaluation seed 100);
# - actor and critic gradients clipped apart at 1.0 (train.max_grad_norm, torchrl's recipe value);
# - algorithm.target_kl 0.03: a batch's epochs stop at a minibatch whose policy is this far from the
#   collecting one; Stable-Baselines3's rule, 1.5 x its usual target of 0.02.
# The train log prints each promotion with its frame count, minutes and cause.
defaults:
  - override /logger: csv

train:
  time_limit_min: 0
  total_frames: 8000000
  lr_schedule: adaptive
  desired_kl: 0.01
  threads: 1
  curriculum:
    start_stage: 1
    final_stage: 5
    promote_success: 0.75
    window: 200
    stage_frames: 1500000
env:
  reward:
    lambda_explore: 0.0
model:
  guidance_prior: true
  prior_form: action
  residual_scale: 1.0
  explore_std: 0.05
algorithm:
  entropy_coeff: 0.0
  target_kl: 0.03
