#!/usr/bin/env bash
# Composed guidance: the corridor_companion scenario (the hallway of Table III with the companion target walking
# beside the robot on its open side) played without guidance, with each term alone and with both, at the weights
# chosen for each task alone and at the companion weight re-chosen on val with the wall term on
# (scripts/select_guidance.sh's companion rule; `colson eval --scenario corridor_companion --split val
# --episodes 1000 --guidance wall:W --guidance companion:C`), a row of its own when it differs from the
# single-task weight. One line per row; the JSON files go to OUT. GUIDED_SAMPLER=torch: the autograd sampler.
# BEST_OF=N and BEST_OF_WEIGHT=C add a row with both terms at companion C and N guided chains per robot, the
# cheapest executed (colson eval --guidance-samples; C chosen by the same rule at that N).
#   bash scripts/composition.sh [POLICY] [WALL_WEIGHT] [COMPANION_WEIGHT] [COMPOSED_COMPANION_WEIGHT] [OUT]
set -euo pipefail
policy=${1:-qsm-a}
wall=${2:-300}
companion=${3:-60}
composed=${4:-50}
out=${5:-docs/results/composition}
mkdir -p "$out"
row() {
  local name=$1; shift
  colson eval --policy "$policy" --scenario corridor_companion --episodes "${EPISODES:-500}" --split "${SPLIT:-test}" \
    --workers "${WORKERS:-1}" --guided-sampler "${GUIDED_SAMPLER:-compiled}" "$@" --no-progress \
    --json "$out/$name.json" > /dev/null
  python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(f\"{sys.argv[2]:<28} success {d['success_rate']:.3f} Col-P {d['human_collision_rate']:.3f} (target {d['target_collision_rate']:.3f}) Col-W {d['wall_collision_rate']:.3f} timeout {d['timeout_rate']:.3f} time {d['nav_time']:.2f} return {d['avg_return']:.3f} FD {d['frechet_distance']:.3f}\")" \
    "$out/$name.json" "${*:-none}"
}
row none
row "wall-$wall" --guidance "wall:$wall"
row "companion-$companion" --guidance "companion:$companion"
row "wall-$wall-companion-$companion" --guidance "wall:$wall" --guidance "companion:$companion"
[ "$composed" = "$companion" ] || row "wall-$wall-companion-$composed" --guidance "wall:$wall" --guidance "companion:$composed"
if [ -n "${BEST_OF:-}" ]; then
  c=${BEST_OF_WEIGHT:?BEST_OF needs BEST_OF_WEIGHT}
  row "wall-$wall-companion-$c-best-of-$BEST_OF" --guidance "wall:$wall" --guidance "companion:$c" \
    --guidance-samples "$BEST_OF"
fi
