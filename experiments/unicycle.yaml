# Beyond the paper: QSM-A for a differential-drive robot (qsm-a-unicycle) in the four conditions of Tables I-II and
# in Tables III-IV's scenarios without and with guidance at the weights stored with the policy. 500 test cases each.
#   colson grid experiments/unicycle.yaml --local     (tables in experiments/unicycle/report/)
report: [circle, hallway, companion]
stages:
  - name: circle
    methods: [{method: QSM-A (unicycle), policy: qsm-a-unicycle}]
    human_models: [orca, sf]
    visibility: [visible, invisible]
    episodes: 500
    split: test
    workers: 2
  - name: hallway
    methods: [{method: QSM-A (unicycle), policy: qsm-a-unicycle}]
    scenarios: [corridor]
    guidance: [[], ["wall"]]
    episodes: 500
    split: test
    workers: 2
  - name: companion
    methods: [{method: QSM-A (unicycle), policy: qsm-a-unicycle}]
    scenarios: [companion]
    guidance: [[], ["companion"]]
    episodes: 500
    split: test
    workers: 2
