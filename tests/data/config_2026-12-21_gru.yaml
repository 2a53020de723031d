seed: 0
device: cpu
env:
  map: stage5
  stage: 5
  num_pursuers: 4
  evader_speed: null
  capture_radius: null
  yaw_rate_max: 0.8
  max_speed:
  - 8.0
  - 4.0
  - 3.0
  visibility_range: 60.0
  lidar_range: 30.0
  lidar_sees_pursuers: true
  dt: 0.1
  max_steps: 3000
  evader_policy: repulsive
  guidance: geodesic
  centring_gain: 1.0
  centring_length: 2.0
  credit: cgca
  crash_terminates: true
  team_crash_distance: 2.0
  collision: shield
  shield_distance: 2.2
  shield_event: inside
  frontier_period: 50
  memory_horizon: 100
  frontier_min_angle_deg: 45.0
  frontier_reach_distance: 12.0
  explore_cell_voxels: 3
  frontier_cell_voxels: 6
  explore_period: 4
  team_spawn_spacing: 24.0
  evader_spawn_min_distance: 12.0
  evader_spawn_max_distance: null
  evader_obstacle_distance: 12.0
  reward:
    lambda_dir: 0.1
    lambda_cap: 10.0
    lambda_qual: 2.0
    lambda_col: 1.0
    lambda_imp: 1.0
    lambda_lazy: 0.005
    lambda_explore: 0.0
    alpha_p: 1.0
    alpha_v: 0.1
    alpha_r: 1.0
    d0: 20.0
    eps: 1.0e-06
baseline:
  name: ours_lite
  profile: lite
  blocks: null
algorithm:
  name: ippo
  critic: decentralised
  gamma: 0.99
  lmbda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 1.0
  loss_critic_type: smooth_l1
  normalize_advantage: true
  clip_value: null
  value_norm: none
  target_kl: 0.03
model:
  name: gru
  actor_cells:
  - 128
  critic_cells:
  - 128
  - 128
  activation: tanh
  init_std: 1.0
  guidance_prior: true
  prior_yaw_gain: 2.0
  prior_form: action
  residual_scale: 1.0
  explore_std: 0.05
  action_likelihood: normal
  gru_hidden: 128
  gru_layers: 1
train:
  num_envs: 256
  rollout_steps: 32
  total_frames: 8000000
  time_limit_min: 80.0
  num_epochs: 4
  minibatch_size: 1024
  lr: 0.0003
  lr_schedule: adaptive
  desired_kl: 0.01
  lr_final_fraction: 0.1
  max_grad_norm: 1.0
  checkpoint_every: 100
  keep_checkpoints: 3
  resume: null
  progress: false
  threads: 1
  compile: false
  curriculum:
    start_stage: 1
    final_stage: 5
    promote_success: 0.75
    window: 200
    stage_frames: 1500000
logger:
  backend: csv
  project: pursuit
  mode: offline
  group: ${baseline.name}
  name: ${baseline.name}_s${seed}
  job_type: train
  log_every: 1
eval:
  suite: main
  checkpoint: null
  episodes: null
  seeds:
  - 0
  - 1
  - 2
  num_envs: 250
  deterministic: true
  job_type: eval
