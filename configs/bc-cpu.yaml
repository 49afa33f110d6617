# colson bc CPU training: the preset with a validation every 250 episodes (1,500 updates) on 300 val
# cases, as the other CPU baselines are validated.
base: bc
val_every_episodes: 250
val_episodes: 300
