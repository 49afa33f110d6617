# The collapse of QVPO (docs/decisions/016-qvpo-stall.md) with and without uniform random actions in the replay
# before the online loop (random_episodes, as the QVPO and DIPO codes start with 10,000 random steps): seeds 1-3
# (seed 1's documented run peaked at 3,000 episodes and fell into timeouts by 3,800), 4,500 episodes each,
# validated every 500.
#   colson grid experiments/qvpo-random-actions.yaml --local; curves: python scripts/learning_curves.py
#   experiments/qvpo-random-actions/{control,random200}/runs/qvpo-seedN --out curves.png
stages:
  - name: control
    mode: train
    methods: [qvpo]
    seeds: [1, 2, 3]
    config: qvpo-random-actions/control.yaml
  - name: random200
    mode: train
    methods: [qvpo]
    seeds: [1, 2, 3]
    config: qvpo-random-actions/random200.yaml
