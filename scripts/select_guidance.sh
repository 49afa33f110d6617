#!/usr/bin/env bash
# Choose the guidance weights on the val split (EPISODES cases, default 100, disjoint from the 500 test cases):
# one line per weight with success, pedestrian and wall collisions (corridor) or success and Frechet distance
# (companion). A weight list of "-" skips that scenario. The rule (docs/DESIGN.md, "Weights"): wall, the highest
# success, ties to the lighter weight; companion, the shortest Frechet distance among weights with success >= 92%.
#   bash scripts/select_guidance.sh [POLICY] [WALL_WEIGHTS] [COMPANION_WEIGHTS]
# CORRIDOR_WIDTH=M and CORRIDOR_OFFSET=M evaluate the corridor at that width and route offset instead of
# SimParams.corridor_width and corridor_offset. For composed guidance, COMPANION_SCENARIO=corridor_companion
# sweeps the companion weight in that scenario and WITH="wall:300" adds fixed terms to every companion row.
# GUIDED_SAMPLER=torch samples with the autograd sampler instead of the compiled one (docs/DESIGN.md);
# SAMPLES=N draws N guided chains per robot and executes the cheapest (colson eval --guidance-samples).
# The shipped weights were chosen with EPISODES=1000, the whole val split (docs/DESIGN.md, "Weights").
set -euo pipefail
policy=${1:-qsm-a}
walls=${2:-"0 1 10 30 100 300"}
companions=${3:-"0 1 3 10 30"}
[ "$walls" = - ] && walls=""
[ "$companions" = - ] && companions=""
episodes=${EPISODES:-100}
chains=(--guided-sampler "${GUIDED_SAMPLER:-compiled}" --guidance-samples "${SAMPLES:-1}")
opts=("${chains[@]}")
[ -n "${CORRIDOR_WIDTH:-}" ] && opts+=(--corridor-width "$CORRIDOR_WIDTH")
[ -n "${CORRIDOR_OFFSET:-}" ] && opts+=(--corridor-offset "$CORRIDOR_OFFSET")
tmp=$(mktemp -d)
show() { python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], *[f'{k}={d[k]:.3f}' if isinstance(d.get(k), float) else f'{k}={d.get(k)}' for k in sys.argv[3:]])" "$@"; }
for w in $walls; do
  colson eval --policy "$policy" --scenario corridor "${opts[@]}" --split val --episodes "$episodes" \
    --workers "${WORKERS:-1}" --guidance "wall:$w" --no-progress --json "$tmp/w.json" > /dev/null
  show "$tmp/w.json" "corridor wall:$w" success_rate human_collision_rate wall_collision_rate nav_time
done
for w in $companions; do
  with=()
  for term in ${WITH:-}; do with+=(--guidance "$term"); done
  colson eval --policy "$policy" --scenario "${COMPANION_SCENARIO:-companion}" --split val --episodes "$episodes" \
    --workers "${WORKERS:-1}" "${chains[@]}" "${with[@]}" --guidance "companion:$w" --no-progress \
    --json "$tmp/c.json" > /dev/null
  show "$tmp/c.json" "${COMPANION_SCENARIO:-companion} ${WITH:-}${WITH:+ }companion:$w" success_rate collision_rate \
    wall_collision_rate nav_time frechet_distance
done
rm -r "$tmp"
