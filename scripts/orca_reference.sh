#!/usr/bin/env bash
# The ORCA reference rows of Tables I and II and the ORCA curve of the success-vs-pedestrians figure:
# ORCA robot, circle crossing, 500 test cases per cell. Writes docs/results/orca-*.json, then the report.
set -euo pipefail
out=${1:-docs/results}
mkdir -p "$out"
for model in orca sf; do
  for vis in visible invisible; do
    for n in 5 10 15 20; do
      colson eval --policy orca --method ORCA --human-model "$model" --"$vis" --humans "$n" --episodes 500 \
        --no-progress --json "$out/orca-$model-$vis-n$n.json" > /dev/null
    done
  done
done
colson report "$out"
