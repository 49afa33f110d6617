algo: qsm-a
seed: 22
sim:
  scenario: circle_crossing
  num_humans: 5
  human_model: orca
  robot_visible: true
  kinematics: holonomic
  dt: 0.25
  time_limit: 30.0
  circle_radius: 4.0
  square_width: 20.0
  corridor_width: 6.0
  corridor_offset: 1.5
  corridor_length: 12.0
  robot_radius: 0.3
  human_radius: 0.3
  robot_v_pref: 1.0
  human_v_pref: 1.0
  companion_target_speed: 0.6
  max_rotation: 0.7853981633974483
  discomfort_dist: 0.2
  discomfort_penalty_factor: 0.5
  discomfort_dt_factor: true
  success_reward: 1.0
  collision_penalty: -0.25
  gamma: 0.9
  max_spawn_attempts: 1000
  orca:
    neighbor_dist: 10.0
    max_neighbors: 10
    time_horizon: 5.0
    time_horizon_obst: 5.0
    radius_margin: 0.01
    robot_safety_space: 0.0
  social_force:
    tau: 0.5
    desired_speed: 1.0
    v0: 10.0
    sigma: 0.3
    speed_cap_factor: 1.3
    fov_deg: 200.0
    out_of_view_weight: 0.5
    fd_step: 0.001
    wall_u0: 10.0
    wall_range: 0.2
qsm:
  gnn:
    hidden: 64
    embed: 32
    layers: 2
  denoiser:
    hidden:
    - 128
    - 128
    time_embed_dim: 32
    num_steps: 100
    beta_min: 0.1
    beta_max: 10.0
  critic:
    hidden:
    - 256
    - 256
  alpha_start: 1.0
  alpha_end: 400.0
  alpha_anneal_episodes: 20000
  gamma: 0.9
  tau: 0.005
  actor_lr: 0.0003
  critic_lr: 0.0003
  batch_size: 128
  exploration_std: 0.1
  target_action_noise: 0.1
  target_sampling_steps: 10
  actor_ema_tau: 0.0
dipo:
  action_lr: 0.03
  action_gradient_steps: 20
  action_grad_ratio: 0.1
  grad_clip: 2.0
  actor_target_tau: 0.005
  eval_noise_scale: 0.0
  action_optimizer: adam
  accumulate: true
awac:
  actor:
    hidden:
    - 256
    - 256
    - 256
    - 256
    tanh_mean: true
    fixed_std: 0.0
  beta: 2.0
  actor_lr: 0.0003
  weight_decay: 0.0001
awr:
  actor:
    hidden:
    - 128
    - 64
    tanh_mean: false
    fixed_std: 0.4
  value:
    hidden:
    - 128
    - 64
  lam: 0.95
  beta: 1.0
  max_weight: 20.0
  window: 50000
  refresh_every: 100
  actor_steps: 5
  critic_lr: 0.01
  actor_lr: 5.0e-05
  momentum: 0.9
  bound_weight: 10.0
bc:
  actor:
    hidden:
    - 256
    - 256
    - 256
    - 256
    tanh_mean: true
    fixed_std: 0.0
  lr: 0.001
qvpo:
  behaviour_samples: 4
  target_samples: 4
  train_samples: 64
  entropy_samples: 10
  eval_samples: 32
  entropy_weight: 0.02
  entropy_weight_min: 0.002
  entropy_anneal_episodes: 20000
  actor_lr: 0.0001
  grad_clip: 2.0
  actor_target_tau: 0.005
qvwr:
  actor:
    hidden:
    - 256
    - 256
    tanh_mean: false
    fixed_std: 0.4
  samples: 4
  temperature: 0.3
  beta: 1.0
  max_weight: 20.0
  actor_lr: 0.0001
  grad_clip: 50.0
  target_sync_every: 50
cawr:
  actor:
    hidden:
    - 256
    - 256
    - 256
    - 256
    tanh_mean: true
    fixed_std: 0.0
  baseline_samples: 4
  beta: 1.0
  max_weight: 20.0
  actor_lr: 0.0003
  weight_decay: 0.0001
num_episodes: 20000
prefill_episodes: 2000
critic_warm_start_updates: 3000
num_envs: 128
bootstrap_timeouts: true
updates_per_episode: 6.0
replay_capacity: 1000000
torch_threads: 1
checkpoint_every_episodes: 2000
val_every_episodes: 1000
val_episodes: 300
log_every_episodes: 200
success_window: 200
