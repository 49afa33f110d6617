# Composed guidance (no paper table): the hallway with a companion target (corridor_companion), the shipped QSM-A
# without guidance, with each term alone at its Tables III-IV weight, with both, and with the companion weight
# chosen again for the composition on the val split with the wall term on (Table IV's rule); also the best of 4
# guided chains. The 500 test cases, then again under sampling seeds 0, 1 and 2.
#   colson grid experiments/composition.yaml --local  (the table in experiments/composition/report/; the seeds'
#   pooled rows: colson report experiments/composition/seeds)
report: [test, test-best-of-4]
stages:
  - name: companion-sweep
    methods: [{method: QSM-A, policy: qsm-a}]
    scenarios: [corridor_companion]
    guidance: [["wall:300", "companion:30"], ["wall:300", "companion:40"], ["wall:300", "companion:50"],
               ["wall:300", "companion:60"], ["wall:300", "companion:70"], ["wall:300", "companion:80"]]
    split: val
    episodes: 1000
    workers: 2
  - name: composed
    select: companion-sweep
    by: guidance
    at_least: {success_rate: 0.92}
    rank: [-frechet_distance]
  - name: test
    methods: [{method: QSM-A, policy: qsm-a}]
    scenarios: [corridor_companion]
    guidance: [[], ["wall:300"], ["companion:60"], ["wall:300", "companion:60"], ["{composed}"]]
    episodes: 500
    split: test
    workers: 2
  # the same variants under sampling seeds 0, 1 and 2 (colson report pools the seeds of each variant)
  - name: seeds
    methods: [{method: QSM-A, policy: qsm-a}]
    seeds: [0, 1, 2]
    scenarios: [corridor_companion]
    guidance: [[], ["wall:300"], ["companion:60"], ["wall:300", "companion:60"], ["{composed}"]]
    episodes: 500
    split: test
    workers: 2
  - name: test-best-of-4
    methods: [{method: QSM-A, policy: qsm-a}]
    scenarios: [corridor_companion]
    guidance: [["wall:300", "companion:60"]]
    guidance_samples: 4
    episodes: 500
    split: test
    workers: 2
