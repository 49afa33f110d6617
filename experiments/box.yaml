# QSM-A on the box robot (SimParams.holonomic_limit: box; docs/decisions/025-holonomic-limit.md): the UTD-6 recipe of
# the shipped qsm-a with only the velocity bound changed (configs/qsm-a-box.yaml), under the shipped policy's
# training seed 21, so that the pair differs in the bound alone; and the paper's schedule on the box
# (configs/qsm-a-paper-schedule-box.yaml, seed 0, beside experiments/paper-schedule.yaml's seed 0 on the disc). Each
# policy on its own robot on the val split (the four Table I-II conditions, then 10-20 visible ORCA pedestrians),
# then the box runs' best checkpoints on the test cases.
#   colson grid experiments/box.yaml        (about 2.5 h and 4 h of training on one core)
report: [test]
stages:
  - name: train
    mode: train
    methods: [qsm-a]
    seeds: [21]
    config: ../configs/qsm-a-box.yaml
  - name: train-paper-schedule
    mode: train
    methods: [qsm-a]
    seeds: [0]
    config: ../configs/qsm-a-paper-schedule-box.yaml
  - name: val
    methods:
      - {method: QSM-A (box) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}
      - {method: QSM-A (disc) seed 21, policy: qsm-a}
      - {method: "QSM-A (box, paper schedule) seed 0",
         policy: "{out}/train-paper-schedule/runs/qsm-a-seed0/best.safetensors"}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 1000
    split: val
    workers: 2
  - name: val-crowds
    methods:
      - {method: QSM-A (box) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}
      - {method: QSM-A (disc) seed 21, policy: qsm-a}
      - {method: "QSM-A (box, paper schedule) seed 0",
         policy: "{out}/train-paper-schedule/runs/qsm-a-seed0/best.safetensors"}
    humans: [10, 15, 20]
    episodes: 300
    split: val
    workers: 2
  - name: test
    methods:
      - {method: QSM-A (box) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}
      - {method: "QSM-A (box, paper schedule) seed 0",
         policy: "{out}/train-paper-schedule/runs/qsm-a-seed0/best.safetensors"}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 10, 15, 20]
    episodes: 500
    split: test
    workers: 2
