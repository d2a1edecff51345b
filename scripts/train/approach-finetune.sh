#!/usr/bin/env bash
# Fine-tune of the shipped model toward moving objects thrown at the camera (the closed loop's
# throws), resumable: data/approach256 first (its val split validates), with the data of the
# shipped model's last steps so it keeps what it learned. See models/MODEL_CARD.md.
#   scripts/train/approach-finetune.sh          # start, from models/minnav_flow.onnx
#   scripts/train/approach-finetune.sh --resume # go on from the run's last checkpoint
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/minnav
[ -d data/approach256 ] || $B gen-data --out data/approach256 --seed 11 --count 1000 --width 256 --height 192 --kind sim --approach-fraction 0.7 --creep-fraction 0.2 --threads 1
[ -d data/mixed256 ] || $B gen-data --out data/mixed256 --seed 1 --count 1500 --width 256 --height 192 --kind mixed --threads 1
[ -d data/creep256 ] || $B gen-data --out data/creep256 --seed 5 --count 500 --width 256 --height 192 --kind sim --creep-fraction 1.0 --threads 1
[ -d data/chairs320 ] || $B gen-data --out data/chairs320 --seed 7 --count 800 --width 320 --height 240 --kind chairs --threads 1
start=(--init-onnx models/minnav_flow.onnx)
[ "${1:-}" = "--resume" ] && start=(--resume)
mkdir -p models/train/half-approach
exec .venv-train/bin/python scripts/train/train.py --variant half --batch 8 --val-every 250 --val-count 86 --log-every 50 \
    --run-dir models/train/half-approach --data data/approach256 data/mixed256 data/chairs320 data/creep256 \
    --width 256 --height 192 --lr 1e-4 --threads 1 --steps 60000 "${start[@]}"
