# colson cawr CPU training, the provisional CAWR baseline (colson.algos.cawr) on the budget of the shipped QSM-A
# (qsm-a-cpu-select.yaml): same simulator, encoders, critics, pre-fill, critic warm start, 20k episodes x 2
# updates. Validation (300 val cases) and checkpoints come every 400 episodes: runs stall into timeouts by about
# 2000 episodes (docs/DESIGN.md, "Baselines"), so the best checkpoint is an early one. The qsm section's alpha
# fields are unused; CAWR's own fields are in the cawr section.
base: cawr
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
checkpoint_every_episodes: 400
val_every_episodes: 400
val_episodes: 300
