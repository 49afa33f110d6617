# QSM-A among varied crowds, shipped as qsm-a-crowd beside the paper-protocol qsm-a (beyond the paper;
# docs/decisions/024-crowd-policy.md): configs/qsm-a-crowd.yaml under three training seeds; the checkpoint to ship
# chosen on the val split only, by the rule of docs/decisions/023-shipping-rule.md over the crowds it was trained
# among (within 0.5 points of the best mean val success, the highest mean val return); then the 500 test cases of
# every crowd size with both pedestrian models, visible and invisible, evaluated once; then its guidance weights on
# val (the rules of experiments/guidance.yaml, in the same hallway, on fewer weights and cases) and its Tables III-IV
# rows on the test cases.
#   colson grid experiments/crowd.yaml        (hours per seed: a cluster, or one stage at a time)
report: [test, hallway, companion-test]
stages:
  - name: train
    mode: train
    methods: [qsm-a]
    seeds: [0, 1, 2]
    config: ../configs/qsm-a-crowd.yaml
  - name: val
    methods:
      - {method: QSM-A (crowds) seed 0, policy: "{out}/train/runs/qsm-a-seed0/best.safetensors"}
      - {method: QSM-A (crowds) seed 1, policy: "{out}/train/runs/qsm-a-seed1/best.safetensors"}
      - {method: QSM-A (crowds) seed 2, policy: "{out}/train/runs/qsm-a-seed2/best.safetensors"}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 10, 15, 20]
    episodes: 300
    split: val
    workers: 2
  - name: ship
    select: val
    by: policy
    near_best: {success_rate: 0.005}
    rank: [avg_return, success_rate]
  - name: test
    methods: [{method: QSM-A (crowds), policy: "{ship.policy}"}]
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 10, 15, 20]
    episodes: 500
    split: test
    workers: 2
  # wall: the highest val success, ties to the lighter weight (listed first)
  - name: wall-sweep
    methods: [{method: QSM-A (crowds), policy: "{ship.policy}"}]
    scenarios: [corridor]
    guidance: [["wall:0"], ["wall:150"], ["wall:300"], ["wall:450"], ["wall:600"]]
    split: val
    episodes: 500
    workers: 2
  - name: wall
    select: wall-sweep
    by: guidance
    rank: [success_rate]
  # companion: the shortest val Frechet distance among the weights that keep val success at 92 % or more
  - name: companion-sweep
    methods: [{method: QSM-A (crowds), policy: "{ship.policy}"}]
    scenarios: [companion]
    guidance: [["companion:0"], ["companion:40"], ["companion:60"], ["companion:80"]]
    split: val
    episodes: 500
    workers: 2
  - name: companion
    select: companion-sweep
    by: guidance
    at_least: {success_rate: 0.92}
    rank: [-frechet_distance]
  - name: hallway
    methods: [{method: QSM-A (crowds), policy: "{ship.policy}"}]
    scenarios: [corridor]
    guidance: [[], ["{wall}"]]
    episodes: 500
    split: test
    workers: 2
  - name: companion-test
    methods: [{method: QSM-A (crowds), policy: "{ship.policy}"}]
    scenarios: [companion]
    guidance: [[], ["{companion}"]]
    episodes: 500
    split: test
    workers: 2
