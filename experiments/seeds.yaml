# Tables I-II and the crowd sizes for the UTD-6 QSM-A checkpoints kept in the repository beside the shipped seed 21
# (training seeds 2, 20, 22 and 23: experiments/candidates/), sampled with seed 0 as the shipped policy's rows, so
# that colson report puts them in one mean +/- std with experiments/shipped.yaml's QSM-A (UTD 6) cells.
#   colson grid experiments/seeds.yaml --local      (then colson report experiments/shipped/circle experiments/seeds/circle)
report: [circle, crowds]
stages:
  - name: circle
    methods: [{method: QSM-A (UTD 6), policy: "experiments/candidates/qsm-a-utd6-seed{seed}/best.safetensors"}]
    seeds: [2, 20, 22, 23]
    eval_seed: 0
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 500
    split: test
    workers: 2
  - name: crowds
    methods: [{method: QSM-A (UTD 6), policy: "experiments/candidates/qsm-a-utd6-seed{seed}/best.safetensors"}]
    seeds: [2, 20, 22, 23]
    eval_seed: 0
    human_models: [orca]
    visibility: [visible, invisible]
    humans: [10, 15, 20]
    episodes: 500
    split: test
    workers: 2
