# The collapse of QVPO (docs/decisions/016-qvpo-stall.md) with and without uniform random actions in the replay
# before the online loop (random_episodes, as the QVPO and DIPO codes start with 10,000 random steps): seed 1, whose
# run peaked at 3,000 episodes and fell into timeouts by 3,800, for 4,500 episodes, validated every 500.
#   colson grid experiments/qvpo-random-actions.yaml --local; val curves in experiments/qvpo-random-actions/*/train
stages:
  - name: control
    mode: train
    methods: [qvpo]
    seeds: [1]
    config: qvpo-random-actions/control.yaml
  - name: random200
    mode: train
    methods: [qvpo]
    seeds: [1]
    config: qvpo-random-actions/random200.yaml
