algo: qvpo
seed: 2
sim:
  scenario: circle_crossing
  num_humans: 5
  human_model: orca
  robot_visible: true
  kinematics: holonomic
  holonomic_limit: disc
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
  max_spawn_attempts: 1000000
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
crowds: []
learner:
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
  tau: 0.005
  actor_lr: 0.0003
  critic_lr: 0.0003
  batch_size: 128
  exploration_std: 0.1
  target_action_noise: 0.1
  target_sampling_steps: 10
  actor_ema_tau: 0.0
params:
  behaviour_samples: 4
  target_samples: 4
  train_samples: 16
  entropy_samples: 10
  eval_samples: 32
  entropy_weight: 0.02
  entropy_weight_min: 0.002
  entropy_anneal_episodes: 20000
  actor_lr: 0.0001
  grad_clip: 2.0
  actor_target_tau: 0.005
num_episodes: 4500
prefill_episodes: 2000
random_episodes: 0
critic_warm_start_updates: 3000
num_envs: 128
bootstrap_timeouts: true
updates_per_episode: 2.0
replay_capacity: 1000000
torch_threads: 1
checkpoint_every_episodes: 500
val_every_episodes: 500
val_episodes: 100
log_every_episodes: 200
success_window: 200
