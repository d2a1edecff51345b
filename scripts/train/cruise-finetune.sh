#!/usr/bin/env bash
# Fine-tune of the shipped model toward the throws without motion on far walls: data/cruise256
# first (its val split validates: forward legs past static scenery, some with a thrown object),
# the thrown objects weighted (--moving-weight), with the data of the shipped model's last steps
# so it keeps what it learned. See models/MODEL_CARD.md.
#   scripts/train/cruise-finetune.sh          # start, from models/minnav_flow.onnx
#   scripts/train/cruise-finetune.sh --resume # go on from the run's last checkpoint
# THREADS (2) sets torch's and gen-data's threads, WEIGHT (8) the moving-object weight, SIGMA_PX (0,
# off) the sigma the thrown objects are pushed up to (train.py --moving-sigma-px), RUN (half-cruise)
# the run's folder under models/train and INIT (models/minnav_flow.onnx) the model it starts from.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/minnav
T=${THREADS:-2}
. scripts/train/datasets.sh
gen_data cruise256 approach256m mixed256 creep256 chairs320
run=models/train/${RUN:-half-cruise}
start=(--init-onnx "${INIT:-models/minnav_flow.onnx}")
[ "${1:-}" = "--resume" ] && start=(--resume)
mkdir -p "$run"
exec .venv-train/bin/python scripts/train/train.py --variant half --batch 8 --val-every 250 --val-count 100 --log-every 50 \
    --run-dir "$run" --data data/cruise256 data/approach256m data/mixed256 data/creep256 data/chairs320 \
    --width 256 --height 192 --lr 1e-4 --threads "$T" --steps 80000 --moving-weight "${WEIGHT:-8}" \
    --moving-sigma-px "${SIGMA_PX:-0}" "${start[@]}"
