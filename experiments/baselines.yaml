# The baselines' rows of Tables I-II and the crowd-size figure: each baseline trained by its CPU config under
# training seeds 1-3 (the shared loop, QSM-A's budget: docs/decisions/018-baselines.md), the best val checkpoint of
# each run evaluated on the 500 test cases; colson report gives mean +/- std over the seeds. Hours per run on a
# CPU: run it on a cluster (--address) or one stage at a time.
#   colson grid experiments/baselines.yaml            (tables and figure in experiments/baselines/report/)
report: [circle, crowds]
stages:
  - name: train
    mode: train
    methods: [bc, awr, awac, qvwr, cawr, dipo, qvpo]
    seeds: [1, 2, 3]
    config: {bc: ../configs/bc-cpu.yaml, awr: ../configs/awr-cpu.yaml, awac: ../configs/awac-cpu.yaml,
             qvwr: ../configs/qvwr-cpu.yaml, cawr: ../configs/cawr-cpu.yaml, dipo: ../configs/dipo-ascent-cpu.yaml,
             qvpo: ../configs/qvpo-cpu.yaml}
  - name: circle
    methods:
      - {method: BC, policy: "{out}/train/runs/bc-seed{seed}/best.safetensors"}
      - {method: AWR, policy: "{out}/train/runs/awr-seed{seed}/best.safetensors"}
      - {method: AWAC, policy: "{out}/train/runs/awac-seed{seed}/best.safetensors"}
      - {method: QVWR, policy: "{out}/train/runs/qvwr-seed{seed}/best.safetensors"}
      - {method: CAWR, policy: "{out}/train/runs/cawr-seed{seed}/best.safetensors"}
      - {method: DIPO, policy: "{out}/train/runs/dipo-seed{seed}/best.safetensors"}
      - {method: QVPO, policy: "{out}/train/runs/qvpo-seed{seed}/best.safetensors"}
    seeds: [1, 2, 3]
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 500
    split: test
    workers: 2
  - name: crowds
    methods:
      - {method: BC, policy: "{out}/train/runs/bc-seed{seed}/best.safetensors"}
      - {method: AWR, policy: "{out}/train/runs/awr-seed{seed}/best.safetensors"}
      - {method: AWAC, policy: "{out}/train/runs/awac-seed{seed}/best.safetensors"}
      - {method: QVWR, policy: "{out}/train/runs/qvwr-seed{seed}/best.safetensors"}
      - {method: CAWR, policy: "{out}/train/runs/cawr-seed{seed}/best.safetensors"}
      - {method: DIPO, policy: "{out}/train/runs/dipo-seed{seed}/best.safetensors"}
      - {method: QVPO, policy: "{out}/train/runs/qvpo-seed{seed}/best.safetensors"}
    seeds: [1, 2, 3]
    human_models: [orca]
    visibility: [visible, invisible]
    humans: [10, 15, 20]
    episodes: 500
    split: test
    workers: 2
