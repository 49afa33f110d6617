# colson qvwr CPU training, the QVWR (QWR) baseline on the budget of the shipped QSM-A (qsm-a-cpu-select.yaml):
# same simulator, encoders, critic head, pre-fill, critic warm start, 20k episodes x 2 updates and dense
# validation. The qsm section's alpha fields are unused; QWR's own fields are in the qvwr section.
base: qvwr
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
val_every_episodes: 1000
val_episodes: 300
