# Tables I and II and the crowd-size figure for the shipped policies and the ORCA robot: circle crossing, the 500
# test cases per cell; 5 pedestrians of both models, visible and invisible (Tables I-II), and 10, 15 and 20 ORCA
# pedestrians (the figure) and 20 social-force ones. The shipped QSM-A is labelled by its 6 updates per episode,
# apart from the 2-update seeds of docs/RESULTS.md.
#   colson grid experiments/shipped.yaml --local      (tables and figure in experiments/shipped/report/)
report: [circle, crowds, orca-sf-crowds]
stages:
  - name: circle
    methods:
      - {method: ORCA, policy: orca}
      - {method: QSM-A (UTD 6), policy: qsm-a}
      - {method: QSM, policy: qsm}
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 20]
    episodes: 500
    split: test
    workers: 2
  - name: crowds
    methods:
      - {method: ORCA, policy: orca}
      - {method: QSM-A (UTD 6), policy: qsm-a}
      - {method: QSM, policy: qsm}
    human_models: [orca]
    visibility: [visible, invisible]
    humans: [10, 15]
    episodes: 500
    split: test
    workers: 2
  # the ORCA robot among 10 and 15 social-force pedestrians, for its reference curve
  - name: orca-sf-crowds
    methods: [{method: ORCA, policy: orca}]
    human_models: [sf]
    visibility: [visible, invisible]
    humans: [10, 15]
    episodes: 500
    split: test
