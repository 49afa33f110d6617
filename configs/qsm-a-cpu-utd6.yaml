# colson qsm-a CPU training at three times the update budget: qsm-a-cpu-select.yaml with 6 instead of 2
# updates per episode (5,857 s of loop clock for seed 8, beside another training, against 2,435 s). Seed 8 learns
# faster and ends straighter than the shipped run of the same seed (docs/DESIGN.md, "Update budget").
base: qsm-a-cpu-select.yaml
updates_per_episode: 6.0
