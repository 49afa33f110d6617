# colson qsm CPU training config: the shipped policies (README, "Training").
base: qsm
params:
  alpha_anneal_episodes: 20000
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
val_every_episodes: 2500
