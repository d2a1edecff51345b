#!/usr/bin/env bash
# The motion head (model.MotionHead, a fifth output channel: is this pixel on an object that
# moves on its own?) trained on the 3-D generator's moving.png masks, with the shipped flow
# network frozen, so the flow and sigma stay the shipped model's. See models/MODEL_CARD.md,
# "A motion head".
#   scripts/train/motion-head.sh          # start, from models/minnav_flow.onnx
#   scripts/train/motion-head.sh --resume # go on from the run's last checkpoint
# THREADS (2) sets torch's and gen-data's threads, POS_WEIGHT (10) a moving pixel's weight in the
# cross-entropy, STEPS (60000: 16500 past the shipped model's 43500) where it stops, RUN
# (half-motion-head) the run's folder under models/train and INIT (models/minnav_flow.onnx) the flow
# model it starts from, HEAD (small) the head: small (model.MotionHead), wide
# (model.WideMotionHead), warp or twin (model.WarpMotionHead, model.TwinMotionHead; a head of another kind in INIT is not loaded), CROP (256x192) the training
# crops (validation is on whole frames), LR (1e-3) Adam's step size (a resume takes the new one),
# EXTRA (none) more data sets of datasets.sh to train on beside the four (far256: the closed
# loop's throws seen from afar; rest256: balls and boxes lying still on the floor, as landed throws), CLOSED_LOOP (none) folders of closed-loop flights' pairs,
# space-separated (scripts/train/closed-loop-pairs.sh: one folder per seed inside, all trained on),
# REPEAT (1) how many times each of those folders is listed (its pairs weigh that many times).
# Export: scripts/train/export.py --checkpoint RUN/checkpoints/best.pt.
set -euo pipefail
cd "$(dirname "$0")/../.."
B=target/release/minnav
T=${THREADS:-2}
. scripts/train/datasets.sh
extra=(${EXTRA:-})
gen_data cruise256 approach256m creep256 pass256 "${extra[@]}"
run=models/train/${RUN:-half-motion-head}
start=(--init-onnx "${INIT:-models/minnav_flow.onnx}")
[ "${1:-}" = "--resume" ] && start=(--resume)
crop=${CROP:-256x192}
flights=()
for dir in ${CLOSED_LOOP:-}; do
    seeds=("$dir"/s*/)
    [ -d "${seeds[0]}" ] || { echo "CLOSED_LOOP: $dir has no seed folders: fly them with scripts/train/closed-loop-pairs.sh" >&2; exit 2; }
    for ((r = 0; r < ${REPEAT:-1}; r++)); do flights+=("${seeds[@]}"); done
done
mkdir -p "$run"
exec .venv-train/bin/python scripts/train/train.py --variant half --batch 8 --val-every 500 --val-count 200 --log-every 50 \
    --run-dir "$run" --data data/cruise256 data/approach256m data/creep256 data/pass256 "${extra[@]/#/data/}" "${flights[@]}" \
    --width "${crop%x*}" --height "${crop#*x}" --lr "${LR:-1e-3}" --threads "$T" --steps "${STEPS:-60000}" --motion \
    --motion-pos-weight "${POS_WEIGHT:-10}" --motion-head "${HEAD:-small}" "${start[@]}"
