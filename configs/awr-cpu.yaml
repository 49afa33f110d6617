# colson awr CPU training, the AWR baseline on the shipped QSM-A's loop (qsm-a-cpu-select.yaml): same
# simulator, encoders, pre-fill, warm starts, 20k episodes and dense validation, with 4 updates per episode
# (one V step and 5 policy steps each) so that AWR's steps per environment sample stay near its code's. The qsm
# section's critic and alpha fields are unused; AWR's own fields are in the awr section.
base: awr
num_episodes: 20000
critic_warm_start_updates: 3000
val_every_episodes: 1000
val_episodes: 300
