# QSM-A on the paper's schedule (configs/qsm-a-paper-schedule.yaml) under three training seeds, and the rule that
# chooses the paper-protocol policy to ship among their best checkpoints, declared before it is applied
# (docs/decisions/023-shipping-rule.md): on the val split only, among the checkpoints whose mean val success over
# the four Table I-II conditions and 10, 15 and 20 visible ORCA pedestrians is within 0.5 points of the best, the
# highest mean val return over the same cells (return rewards arriving sooner; crowds count as terms).
#   colson grid experiments/paper-schedule.yaml        (hours per seed: a cluster, or one stage at a time)
stages:
  - name: train
    mode: train
    methods: [qsm-a]
    seeds: [0, 1, 2]
    config: ../configs/qsm-a-paper-schedule.yaml
  - name: val
    methods:
      - {method: QSM-A (paper schedule) seed 0, policy: "{out}/train/runs/qsm-a-seed0/best.safetensors"}
      - {method: QSM-A (paper schedule) seed 1, policy: "{out}/train/runs/qsm-a-seed1/best.safetensors"}
      - {method: QSM-A (paper schedule) seed 2, policy: "{out}/train/runs/qsm-a-seed2/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 21, policy: qsm-a}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 1000
    split: val
    workers: 2
  - name: val-crowds
    methods:
      - {method: QSM-A (paper schedule) seed 0, policy: "{out}/train/runs/qsm-a-seed0/best.safetensors"}
      - {method: QSM-A (paper schedule) seed 1, policy: "{out}/train/runs/qsm-a-seed1/best.safetensors"}
      - {method: QSM-A (paper schedule) seed 2, policy: "{out}/train/runs/qsm-a-seed2/best.safetensors"}
      - {method: QSM-A (UTD 6) seed 21, policy: qsm-a}
    humans: [10, 15, 20]
    episodes: 300
    split: val
    workers: 2
  - name: ship
    select: [val, val-crowds]
    by: policy
    near_best: {success_rate: 0.005}
    rank: [avg_return, success_rate]
  - name: test
    methods: [{method: QSM-A (shipped by the rule), policy: "{ship.policy}"}]
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 10, 15, 20]
    episodes: 500
    split: test
    workers: 2
  # every seed's best checkpoint on the test cases: the paper-schedule rows (mean +/- std over the seeds)
  - name: rows
    methods: [{method: QSM-A (paper schedule), policy: "{out}/train/runs/qsm-a-seed{seed}/best.safetensors"}]
    seeds: [0, 1, 2]
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 500
    split: test
    workers: 2
report: [test, rows]
