#!/usr/bin/env bash
# Choose the policy to ship among training checkpoints on the val split (never on the 500 test cases): one
# line per checkpoint with success, collision and time on each condition of CONDITIONS (default the training
# condition, 5 visible ORCA pedestrians), then their mean success, best first. Ship the first: copy a
# best.safetensors and its .json to src/colson/pretrained/NAME.*. Ties keep the order given: list the shipped
# policy first, so that a new checkpoint replaces it only by doing better.
#   bash scripts/select_policy.sh [EPISODES] CHECKPOINT...
#   e.g. bash scripts/select_policy.sh 1000 runs/qsm-a30k-seed*/{best,last}.safetensors
#   CONDITIONS="orca:visible orca:invisible sf:visible sf:invisible" bash scripts/select_policy.sh 1000 ...
set -euo pipefail
episodes=$1; shift
conditions=${CONDITIONS:-orca:visible}
tmp=$(mktemp -d)
for ckpt in "$@"; do
  line=""
  for cond in $conditions; do
    model=${cond%%:*}; vis=${cond##*:}
    colson eval --policy "$ckpt" --human-model "$model" --"$vis" --split val --episodes "$episodes" \
      --workers "${WORKERS:-1}" --no-progress --json "$tmp/r.json" > /dev/null
    line+=$(python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(f\" {d['success_rate']:.4f} {d['collision_rate']:.4f} {d['nav_time']:.2f}\", end='')" "$tmp/r.json")
  done
  python3 -c "import sys; v=sys.argv[2].split(); s=[float(x) for x in v[0::3]]; print(f'{sum(s)/len(s):.4f} |', sys.argv[2].strip(), '|', sys.argv[1])" "$ckpt" "$line"
done | sort -s -k1,1nr | sed '1s/$/  <- selected/'  # stable: a tie keeps the order given
echo "columns: mean success | per condition ($conditions): success collision time | checkpoint"
rm -r "$tmp"
