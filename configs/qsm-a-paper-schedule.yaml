# colson qsm-a on the paper's schedule: 100,000 online episodes, one update each, alpha annealed over all of them
# (the preset), with the critic warm start of the CPU configs (docs/decisions/011-critic-warm-start.md), validated
# every 2,500 episodes on 300 val cases. About 1.3 h of loop per seed at the measured 29 updates/s.
base: qsm-a
critic_warm_start_updates: 3000
val_every_episodes: 2500
val_episodes: 300
checkpoint_every_episodes: 2500
