# Tables I and II for the shipped policies and the ORCA robot: 3 methods x 2 pedestrian models x 2 visibilities
# on the 500 test cases (`colson grid configs/grid-shipped.yaml --out results/shipped`, then
# `colson report results/shipped`). Training seeds go in a policy path as {seed}; see `colson.grid`.
methods:
  - orca
  - {method: QSM-A, policy: qsm-a}
  - {method: QSM, policy: qsm}
seeds: [0]
human_models: [orca, sf]
visibility: [visible, invisible]
episodes: 500
split: test
