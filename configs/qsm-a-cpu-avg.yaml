# colson qsm-a CPU training with an averaged actor: qsm-a-cpu-select.yaml plus actor_ema_tau 0.001, so that
# validation and best.safetensors use the Polyak average of the actor (the online training is unchanged).
base: qsm-a
learner:
  actor_ema_tau: 0.001
params:
  alpha_anneal_episodes: 20000
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
val_every_episodes: 1000
val_episodes: 300
