# Tables III and IV for the shipped QSM-A, with every choice made on the val split first: the hallway's layout
# from unguided runs only (docs/decisions/002-corridor-layout.md), then the wall and companion weights
# (docs/decisions/009-guidance-weights.md) and the companion weight of the best of 4 guided chains
# (docs/decisions/008-best-of-n-guided-chains.md); then the 500 test cases, once.
#   colson grid experiments/guidance.yaml --local     (tables in experiments/guidance/report/)
report: [hallway, companion-test, companion-best-of-4-test]
stages:
  # the widest hallway in which some route clearance leaves the unguided policy at most 10 % val success (the
  # challenge Table III asks for), and at that width the largest such clearance
  - name: layout-sweep
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [corridor]
    corridor_widths: [4.5, 5.0, 5.5, 6.0]
    corridor_clearances: [0.5, 0.6, 0.7, 0.8, 1.0, 1.2, 1.5]
    split: val
    episodes: 300
    workers: 2
  - name: layout
    select: layout-sweep
    by: layout
    at_most: {success_rate: 0.10}
    rank: [corridor_width, corridor_clearance]
  # wall: the highest val success, ties to the lighter weight (listed first)
  - name: wall-sweep
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [corridor]
    corridor_widths: ["{layout.corridor_width}"]
    corridor_clearances: ["{layout.corridor_clearance}"]
    guidance: [["wall:0"], ["wall:100"], ["wall:150"], ["wall:200"], ["wall:250"], ["wall:300"], ["wall:350"],
               ["wall:400"], ["wall:450"], ["wall:500"], ["wall:600"], ["wall:800"], ["wall:1000"]]
    split: val
    episodes: 1000
    workers: 2
  - name: wall
    select: wall-sweep
    by: guidance
    rank: [success_rate]
  # companion: the shortest val Frechet distance among the weights that keep val success at 92 % or more
  - name: companion-sweep
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [companion]
    guidance: [["companion:0"], ["companion:30"], ["companion:40"], ["companion:50"], ["companion:60"],
               ["companion:70"], ["companion:80"], ["companion:90"], ["companion:100"]]
    split: val
    episodes: 1000
    workers: 2
  - name: companion
    select: companion-sweep
    by: guidance
    at_least: {success_rate: 0.92}
    rank: [-frechet_distance]
  - name: companion-best-of-4-sweep
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [companion]
    guidance: [["companion:30"], ["companion:40"], ["companion:50"], ["companion:60"], ["companion:70"],
               ["companion:80"]]
    guidance_samples: 4
    split: val
    episodes: 1000
    workers: 2
  - name: companion-best-of-4
    select: companion-best-of-4-sweep
    by: guidance
    at_least: {success_rate: 0.92}
    rank: [-frechet_distance]
  # the test cases
  - name: hallway
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [corridor]
    corridor_widths: ["{layout.corridor_width}"]
    corridor_clearances: ["{layout.corridor_clearance}"]
    guidance: [[], ["{wall}"]]
    episodes: 500
    split: test
    workers: 2
  - name: companion-test
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [companion]
    guidance: [[], ["{companion}"]]
    episodes: 500
    split: test
    workers: 2
  - name: companion-best-of-4-test
    methods: [{method: QSM-A (UTD 6), policy: qsm-a}]
    scenarios: [companion]
    guidance: [["{companion-best-of-4}"]]
    guidance_samples: 4
    episodes: 500
    split: test
    workers: 2
