# colson qvpo CPU training, the QVPO baseline on the budget of the shipped QSM-A (qsm-a-cpu-select.yaml): same
# simulator, encoders, critics, pre-fill, critic warm start, 20k episodes x 2 updates. Two departures keep it
# within reach of a CPU: 16 candidate chains per state in the policy step instead of QVPO's 64 (the 64 made an
# update 0.64 s, 11x QSM's: `python benchmarks/train_throughput.py --quick --config configs/qvpo.yaml`), and a
# validation on 100 val cases (each val step runs 32 full chains per case). Validation and checkpoints come every
# 1000 episodes: seed 1 peaked at 3000 (89% val) and had collapsed into timeouts by 3800 (docs/DESIGN.md,
# "Baselines"); every 2000 saw only 13% and 0%. The qsm section's alpha fields are unused; QVPO's own fields are
# in the qvpo section.
base: qvpo
params:
  train_samples: 16
num_episodes: 20000
critic_warm_start_updates: 3000
updates_per_episode: 2.0
checkpoint_every_episodes: 1000
val_every_episodes: 1000
