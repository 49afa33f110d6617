#!/usr/bin/env bash
# The corridor scenario's layout (SimParams.corridor_width and corridor_offset), chosen on the val split from
# unguided runs only: a hallway WIDTH metres wide whose route keeps CLEARANCE metres between the robot and the
# right-hand wall (corridor_offset = WIDTH / 2 - robot radius - CLEARANCE). Rule: the widest hallway on the
# grid in which some clearance of at least 0.5 m leaves the unguided policy at most 10% success on EPISODES
# val cases (the challenge Table III asks for; default 100), and at that width the largest such clearance.
# Widths stop at 6 m: a policy whose unguided failure depends on the clearance alone (the shipped one fails in
# every width from 4.5 to 8 m at the same clearances) would push the width without limit. Clearances run on
# until the unguided policy passes: a choice at the grid's largest clearance is flagged, the grid is to be extended.
# The ORCA robot, which sees the walls, runs beside it to show each layout is passable. One line per layout
# and policy.
#   bash scripts/corridor_layout.sh [POLICY] [WIDTHS] [CLEARANCES]
# OFFSET=M in the environment fixes the route offset instead (OFFSET=0: the route on the centre line).
set -euo pipefail
policy=${1:-qsm-a}
widths=${2:-"4.5 5.0 5.5 6.0"}
clearances=${3:-"0.5 0.6 0.7 0.8 1.0 1.2 1.5"}
[ -n "${OFFSET:-}" ] && clearances=-  # one pass per width at the given offset
tmp=$(mktemp -d)
for width in $widths; do
  for clear in $clearances; do
    offset=${OFFSET:-$(python3 -c "from colson.sim.state import SimParams as S; print(round($width / 2 - S.robot_radius - $clear, 3))")}
    for p in orca "$policy"; do
      colson eval --policy "$p" --scenario corridor --corridor-width "$width" --corridor-offset "$offset" \
        --split val --episodes "${EPISODES:-100}" --workers "${WORKERS:-1}" --no-progress --json "$tmp/r.json" > /dev/null
      # one line per layout and policy; the evaluated policy's success also goes to the grid the rule reads
      python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(f\"width {sys.argv[2]} offset {sys.argv[3]} {sys.argv[4]:>8}: success {d['success_rate']:.2f} Col-P {d['human_collision_rate']:.2f} Col-W {d['wall_collision_rate']:.2f} timeout {d['timeout_rate']:.2f}\"); sys.argv[5] == 'grid' and print(sys.argv[2], sys.argv[6], sys.argv[3], d['success_rate'], file=open(sys.argv[7], 'a'))" \
        "$tmp/r.json" "$width" "$offset" "$p" "$([ "$p" = "$policy" ] && echo grid || echo -)" "$clear" "$tmp/grid.txt"
    done
  done
done
# The rule: widest width with a clearance >= 0.5 m at <= 10% unguided success, then the largest such clearance.
[ -z "${OFFSET:-}" ] && python3 - "$tmp/grid.txt" <<'PY'
import sys
rows = [line.split() for line in open(sys.argv[1])]
ok = [(float(w), float(c), o) for w, c, o, s in rows if float(c) >= 0.5 and float(s) <= 0.10]
if ok:
    w, c, o = max(ok)
    print(f"chosen: --corridor-width {w:g} --corridor-offset {o} (clearance {c:g} m)")
    if c == max(float(r[1]) for r in rows):
        print("note: the largest clearance on the grid; extend CLEARANCES, the rule's choice may lie beyond it")
else:
    print("chosen: none (no layout on the grid meets the rule)")
PY
rm -r "$tmp"
