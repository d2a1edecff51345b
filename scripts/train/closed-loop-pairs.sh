#!/usr/bin/env bash
# Closed-loop flights as motion-head training data: each seed is flown with `minnav sim --flow
# onnx --pairs OUT/sN` (its own folder: two flights must not write one manifest at once), JOBS
# at a time. Kept: every EVERY-th pair (default 30), every pair with 25+ px of a thrown object,
# and every pair where the config's motion head calls 25+ static px moving at the config's
# [detector.onnx] min_moving_prob (hard negatives). A seed whose OUT/sN/manifest.json exists is
# not flown again, so the same command resumes. Train on them with motion-head.sh's CLOSED_LOOP.
#
# Usage: scripts/train/closed-loop-pairs.sh CONFIG OUT SEED|A..B [SEED|A..B ...]
#   CONFIG  the config the flights fly with (its model and gate pick the hard negatives)
#   OUT     the folder of per-seed folders (e.g. data/closed-loop-twin-far)
# Environment: JOBS (default: the number of cores), EVERY (30), MINNAV (the binary; default
# target/release/minnav).
# Example: scripts/train/closed-loop-pairs.sh docs/bench-onnx-twin/twin-far.toml data/closed-loop-twin-far 1000..1040
set -euo pipefail
if [ $# -lt 3 ]; then
    sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
cfg=$1 out=$2
shift 2
[ -f "$cfg" ] || { echo "no config file $cfg: give the path of a TOML config (e.g. docs/bench-onnx-twin/twin-far.toml)" >&2; exit 2; }
root="$(cd "$(dirname "$0")/../.." && pwd)"
. "$root/scripts/seed-args.sh"
seed_args "$@"
minnav_bin "$root"
mkdir -p "$out"
todo_seeds "$out/s%s/manifest.json"
fly_todo \
    '"$0" sim --seed {} --flow onnx --config "$1" --pairs "$2/s{}" --pairs-every "$3" --plot "$2/s{}.svg" --json > "$2/s{}.out" 2>&1 || echo "seed {} failed: see $2/s{}.out" >&2' \
    "$bin" "$cfg" "$out" "${EVERY:-30}"
for s in "${seeds[@]}"; do
    [ -s "$out/s$s/manifest.json" ] || { echo "seed $s has no pairs in $out/s$s: run the same command again to fly it" >&2; exit 1; }
done
python3 - "$out" "${seeds[@]}" <<'EOF'
import collections, json, sys
out, seeds = sys.argv[1], sys.argv[2:]
kinds = collections.Counter()
for s in seeds:
    for p in json.load(open(f"{out}/s{s}/manifest.json"))["pairs"]:
        kinds[(p["motion"], p["split"])] += 1
for (motion, split), n in sorted(kinds.items()):
    print(f"{motion:26} {split:5} {n}")
EOF
