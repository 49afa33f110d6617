# The shipped QSM-A and QSM: training (the CPU recipe, docs/decisions/011-013), then the choice of the QSM-A to ship
# among the training seeds' best checkpoints on 1000 val cases of each Table I-II condition: the highest mean val
# success, ties to the seed listed first (docs/decisions/014-policy-selection.md). About 75 minutes per QSM-A
# seed on one core of the 2-core machine.
#   colson grid experiments/training.yaml --local; the chosen checkpoint is in experiments/training/ship.json
stages:
  - name: train
    mode: train
    methods: [qsm-a]
    seeds: [21, 20, 22, 23, 2, 8, 1]
    config: ../configs/qsm-a-cpu-utd6.yaml
  - name: train-qsm
    mode: train
    methods: [qsm]
    seeds: [0]
    config: ../configs/qsm-cpu.yaml
  - name: val
    methods:
      - {method: QSM-A (UTD 6) seed 21, policy: "{out}/train/runs/qsm-a-seed21/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 20, policy: "{out}/train/runs/qsm-a-seed20/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 22, policy: "{out}/train/runs/qsm-a-seed22/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 23, policy: "{out}/train/runs/qsm-a-seed23/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 2, policy: "{out}/train/runs/qsm-a-seed2/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 8, policy: "{out}/train/runs/qsm-a-seed8/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 1, policy: "{out}/train/runs/qsm-a-seed1/best.safetensors"}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 1000
    split: val
    workers: 2
  - name: ship
    select: val
    by: policy
    rank: [success_rate]
