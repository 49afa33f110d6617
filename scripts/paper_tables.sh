#!/usr/bin/env bash
# Tables I-IV and the success-vs-pedestrians figure for the shipped policies (plus the ORCA rows from
# scripts/orca_reference.sh), 500 test cases per cell, then `colson report`.
#   bash scripts/paper_tables.sh [RESULTS_DIR] [POLICIES...]      default: docs/results qsm-a qsm
# Guidance weights (chosen on the val split by scripts/select_guidance.sh): WALL_WEIGHT, COMPANION_WEIGHT;
# GUIDED_SAMPLER=torch samples guided rows with the autograd sampler instead of the compiled one.
# COMPANION_BEST_OF=N and COMPANION_BEST_OF_WEIGHT=W add a Table IV row of N guided chains per robot, the
# cheapest executed (colson eval --guidance-samples; its weight chosen at that N), beside the paper's one-chain row.
# TABLES=circle runs only Tables I-II and the figure; TABLES=guidance only Tables III-IV. WORKERS=2: processes.
set -euo pipefail
out=${1:-docs/results}
shift || true
policies=${*:-qsm-a qsm}
mkdir -p "$out"
wall=${WALL_WEIGHT:-1}
companion=${COMPANION_WEIGHT:-1}
tables=${TABLES:-all}
# the shipped QSM-A is trained with 6 updates per episode (configs/qsm-a-cpu-utd6.yaml), so its rows are apart
# from the 2-update seeds' "QSM-A" rows
label() { case "$1" in qsm-a) echo "QSM-A (UTD 6)";; qsm) echo "QSM";; *) echo "$1";; esac; }
train_seed() { python3 -c "import sys; from colson.policy import load_policy; print(load_policy(sys.argv[1]).config.seed)" "$1"; }
for p in $policies; do
  [ "$tables" = guidance ] && break
  # Tables I-II and the figure's cells (ORCA pedestrians), labelled with the policy's own training seed
  HUMANS="5 10 15 20" bash "$(dirname "$0")/seed_tables.sh" "$p" "$(label "$p")" "$(train_seed "$p")" "$out" \
    > /dev/null
done
# Tables III and IV: the main policy, trained without walls and without a companion objective
main=${policies%% *}
if [ "$tables" != circle ]; then
w="--workers ${WORKERS:-1} --episodes 500 --no-progress --guided-sampler ${GUIDED_SAMPLER:-compiled}"
colson eval --policy "$main" --method "$(label "$main")" --scenario corridor $w --json "$out/$main-corridor.json" \
  > /dev/null
colson eval --policy "$main" --method "$(label "$main")" --scenario corridor --guidance "wall:$wall" $w \
  --json "$out/$main-corridor-wall.json" > /dev/null
colson eval --policy "$main" --method "$(label "$main")" --scenario companion $w --json "$out/$main-companion.json" \
  > /dev/null
colson eval --policy "$main" --method "$(label "$main")" --scenario companion --guidance "companion:$companion" $w \
  --json "$out/$main-companion-guided.json" > /dev/null
if [ -n "${COMPANION_BEST_OF:-}" ]; then
  colson eval --policy "$main" --method "$(label "$main")" --scenario companion \
    --guidance "companion:${COMPANION_BEST_OF_WEIGHT:?COMPANION_BEST_OF needs COMPANION_BEST_OF_WEIGHT}" \
    --guidance-samples "$COMPANION_BEST_OF" $w --json "$out/$main-companion-guided-best-of-$COMPANION_BEST_OF.json" \
    > /dev/null
fi
fi
colson report "$out"
