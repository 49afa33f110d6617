# colson qsm-a CPU training, validated densely: the shipped config (qsm-a-cpu.yaml) with a validation every
# 1000 episodes on 300 val cases, so that the best checkpoint is chosen among 20. Validation has its own
# environments and generator: the training itself is the same, episode for episode.
base: qsm-a
params:
  alpha_anneal_episodes: 20000
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
val_every_episodes: 1000
val_episodes: 300
