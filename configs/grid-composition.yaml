# Composed guidance over sampling seeds: the shipped QSM-A in the hallway with a companion target, without
# guidance, with each term alone, and with both at the single-task weights and at the companion weight chosen for
# the composition (README, "Composed guidance"), on the 500 test cases under three sampling seeds, which
# `colson report` pools into one row per variant
# (`colson grid configs/grid-composition.yaml --out results/composition`, then `colson report results/composition`).
methods:
  - {method: QSM-A, policy: qsm-a}
seeds: [0, 1, 2]
scenarios: [corridor_companion]
guidance: [[], ["wall:300"], ["companion:60"], ["wall:300", "companion:60"], ["wall:300", "companion:50"]]
episodes: 500
split: test
