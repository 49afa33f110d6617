#!/usr/bin/env bash
# How wide the corridor scenario is (SimParams.corridor_width), chosen on the val split before any guidance:
# the widest corridor on the grid where the unguided policy succeeds in at most 10% of 100 val cases (the
# challenge Table III asks for), with the ORCA robot, which sees the walls, beside it to show each corridor is
# passable. One line per width and policy: success, pedestrian and wall collisions, timeouts.
#   bash scripts/corridor_width.sh [POLICY] [WIDTHS]
set -euo pipefail
policy=${1:-qsm-a}
widths=${2:-"2.0 3.0 3.5 3.75 4.0 4.25 4.5 5.0"}
tmp=$(mktemp -d)
for width in $widths; do
  for p in orca "$policy"; do
    colson eval --policy "$p" --scenario corridor --corridor-width "$width" --split val --episodes 100 \
      --workers "${WORKERS:-1}" --no-progress --json "$tmp/r.json" > /dev/null
    python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(f\"width {sys.argv[2]} {sys.argv[3]:>8}: success {d['success_rate']:.2f} Col-P {d['human_collision_rate']:.2f} Col-W {d['wall_collision_rate']:.2f} timeout {d['timeout_rate']:.2f}\")" \
      "$tmp/r.json" "$width" "$p"
  done
done
rm -r "$tmp"
