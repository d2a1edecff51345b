#!/usr/bin/env bash
# Flies chosen seeds of one method, each seed as its own `minnav bench` part, JOBS at a time,
# then joins the parts with scripts/bench-merge.py. For a trial on the seeds a change is about
# (the failures of a report, say), and for a whole range flown in pieces that can be resumed:
# a seed whose part is already in OUTDIR is not flown again.
#
# Usage: scripts/bench-seeds.sh CONFIG METHOD OUTDIR SEED|A..B [SEED|A..B ...]
#   CONFIG  a config file (each flight runs one ONNX Runtime thread per core: set
#           flow.onnx_threads = 1 in it for the network)
#   METHOD  one of `minnav bench`'s methods (minnav-onnx, minnav-oracle, ...)
#   OUTDIR  where the parts (sN.json, sN.out) and the joined report (merged.json) go
# Environment: JOBS (default: the number of cores), MINNAV (the binary; default
# target/release/minnav).
# Example: scripts/bench-seeds.sh docs/bench-onnx-twin/run-prob.toml minnav-onnx target/rp 0..100
set -euo pipefail
if [ $# -lt 4 ]; then
    sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
cfg=$1 method=$2 out=$3
shift 3
[ -f "$cfg" ] || { echo "no config file $cfg: give the path of a TOML config (e.g. config/default.toml)" >&2; exit 2; }
root="$(cd "$(dirname "$0")/.." && pwd)"
. "$root/scripts/seed-args.sh"
seed_args "$@"
minnav_bin "$root"
mkdir -p "$out"
todo_seeds "$out/s%s.json"
fly_todo \
    '"$0" bench --seeds {}..$(({} + 1)) --methods "$1" --config "$2" --threads 1 --json "$3/s{}.json.part" > "$3/s{}.out" 2>&1 && mv "$3/s{}.json.part" "$3/s{}.json" || echo "seed {} failed: see $3/s{}.out" >&2' \
    "$bin" "$method" "$cfg" "$out"
parts=()
for s in "${seeds[@]}"; do
    [ -s "$out/s$s.json" ] || { echo "seed $s has no report in $out: not joined (run the same command again to fly it)" >&2; exit 1; }
    parts+=("$out/s$s.json")
done
sorted=($(printf '%s\n' "${seeds[@]}" | sort -n -u))
if [ $((sorted[-1] - sorted[0] + 1)) -ne ${#sorted[@]} ]; then
    echo "the seeds are not one range: no merged.json; each seed's report is $out/sN.json (compare them with another report: scripts/bench-diff.py BEFORE.json $out/s*.json)" >&2
    exit 0
fi
python3 "$root/scripts/bench-merge.py" "$out/merged.json" "${parts[@]}"
