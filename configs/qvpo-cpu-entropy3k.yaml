# colson qvpo CPU training with the entropy weight annealed over 3000 episodes instead of 20000: otherwise
# configs/qvpo-cpu.yaml (its header says what departs from QVPO's code). QVPO anneals w_ent over the run's
# environment steps; on the 20000-episode schedule w_ent is still 0.017 at 3000 episodes, about where the
# qvpo-cpu.yaml runs stalled. On this schedule seed 1 reached 95% val at 4000 episodes and began to stall at
# 4400: the stall comes later, it does not go away (docs/DESIGN.md, "Baselines").
base: qvpo
params:
  train_samples: 16
  entropy_anneal_episodes: 3000
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
checkpoint_every_episodes: 1000
val_every_episodes: 1000
