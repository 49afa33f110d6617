#!/usr/bin/env bash
# One training seed's cells of Tables I and II (5 pedestrians, ORCA and social force, visible and invisible,
# 500 test cases each), so that `colson report` shows mean ± std over seeds.
#   bash scripts/seed_tables.sh POLICY METHOD TRAIN_SEED [RESULTS_DIR]
#   e.g. bash scripts/seed_tables.sh runs/qsm-a-seed1/best.safetensors QSM-A 1
set -euo pipefail
policy=$1 method=$2 seed=$3 out=${4:-docs/results}
stem=$(echo "$method" | tr 'A-Z' 'a-z')-seed$seed
mkdir -p "$out"
for model in orca sf; do
  for vis in visible invisible; do
    colson eval --policy "$policy" --method "$method" --train-seed "$seed" --human-model "$model" --"$vis" \
      --humans 5 --episodes 500 --no-progress --json "$out/$stem-$model-$vis-n5.json" > /dev/null
  done
done
colson report "$out"
