#!/usr/bin/env bash
# Choose the policy to ship among training checkpoints on the val split (never on the 500 test cases): one
# line per checkpoint with success, collision and time on the training condition (5 visible ORCA pedestrians),
# best first. Ship the first: copy a best.safetensors and its .json to src/colson/pretrained/NAME.*.
#   bash scripts/select_policy.sh [EPISODES] CHECKPOINT...
#   e.g. bash scripts/select_policy.sh 1000 runs/qsm-a30k-seed*/{best,last}.safetensors
set -euo pipefail
episodes=$1; shift
tmp=$(mktemp -d)
for ckpt in "$@"; do
  colson eval --policy "$ckpt" --split val --episodes "$episodes" --workers "${WORKERS:-1}" --no-progress \
    --json "$tmp/r.json" > /dev/null
  python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(f\"{d['success_rate']:.4f} {d['collision_rate']:.4f} {d['nav_time']:.2f} {sys.argv[2]}\")" \
    "$tmp/r.json" "$ckpt"
done | sort -k1,1nr -k2,2n | sed '1s/$/  <- selected/'
rm -r "$tmp"
