# QSM-A on the box robot (SimParams.holonomic_limit: box, configs/qsm-a-box.yaml; docs/decisions/025-holonomic-limit.md):
# the UTD-6 recipe of the shipped qsm-a with only the velocity bound changed, under the shipped policy's training
# seed 21, so that the pair differs in the bound alone; each policy on its own robot on the val split (the four
# Table I-II conditions, then 10-20 visible ORCA pedestrians), then the box run's best checkpoint on the test cases.
#   colson grid experiments/box.yaml        (about 2.5 h of training on one core)
report: [test]
stages:
  - name: train
    mode: train
    methods: [qsm-a]
    seeds: [21]
    config: ../configs/qsm-a-box.yaml
  - name: val
    methods:
      - {method: QSM-A (box) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}
      - {method: QSM-A (disc) seed 21, policy: qsm-a}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 1000
    split: val
    workers: 2
  - name: val-crowds
    methods:
      - {method: QSM-A (box) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}
      - {method: QSM-A (disc) seed 21, policy: qsm-a}
    humans: [10, 15, 20]
    episodes: 300
    split: val
    workers: 2
  - name: test
    methods: [{method: QSM-A (box) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}]
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 10, 15, 20]
    episodes: 500
    split: test
    workers: 2
