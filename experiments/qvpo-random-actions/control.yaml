# configs/qvpo-cpu.yaml, cut to 4,500 episodes, validated and checkpointed every 500
base: ../../configs/qvpo-cpu.yaml
num_episodes: 4500
val_every_episodes: 500
checkpoint_every_episodes: 500
