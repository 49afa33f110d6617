#!/usr/bin/env bash
# One training seed's cells of Tables I and II (5 pedestrians, ORCA and social force, visible and invisible,
# 500 test cases each), so that `colson report` shows mean ± std over seeds.
#   bash scripts/seed_tables.sh POLICY METHOD TRAIN_SEED [RESULTS_DIR]
#   e.g. bash scripts/seed_tables.sh runs/qsm-a-seed1/best.safetensors QSM-A 1
set -euo pipefail
policy=$1 method=$2 seed=$3 out=${4:-docs/results}
# file stem from the label: "QSM-A (UTD 6)" -> qsm-a-utd-6-seedS
stem=$(echo "$method" | tr 'A-Z' 'a-z' | tr -cs 'a-z0-9\n' '-' | sed 's/-$//')-seed$seed
mkdir -p "$out"
humans=${HUMANS:-5}  # HUMANS="5 10 15 20" adds the success-vs-pedestrians cells (ORCA pedestrians)
for model in orca sf; do
  for vis in visible invisible; do
    for n in $humans; do
      [ "$model" = sf ] && [ "$n" != 5 ] && continue
      colson eval --policy "$policy" --method "$method" --train-seed "$seed" --human-model "$model" --"$vis" \
        --humans "$n" --episodes 500 --workers "${WORKERS:-1}" --no-progress --json "$out/$stem-$model-$vis-n$n.json" > /dev/null
    done
  done
done
colson report "$out"
