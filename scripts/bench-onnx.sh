#!/usr/bin/env bash
# The network in closed loop, with and without exploration. Writes docs/bench-onnx.json (every run)
# and prints the table and the wall time. Perception is rendered at 320x240 for the network
# (config/default.toml's [sim.onnx]; its flow is too coarse at the simulator's default 160x120:
# models/MODEL_CARD.md, "Perception at 320x240").
# Usage: scripts/bench-onnx.sh [SEEDS] (default 0..100). The config is config/default.toml with
# flow.onnx_threads = 1 (two flights run at once, one per core); it is written to
# target/bench-onnx320.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${1:-0..100}"
cargo build --release
mkdir -p target
sed -e 's/^onnx_threads = 2 /onnx_threads = 1 /' config/default.toml > target/bench-onnx320.toml
grep -q "^onnx_threads = 1" target/bench-onnx320.toml || { echo "config/default.toml changed: cannot set onnx_threads = 1" >&2; exit 1; }
start=$(date +%s)
load=$(cut -d" " -f1 /proc/loadavg)
./target/release/minnav bench --seeds "$seeds" --methods minnav-onnx,minnav-onnx-no-explore \
    --config target/bench-onnx320.toml --threads 2 --json docs/bench-onnx.json
end=$(date +%s)
echo "wall time: $((end - start)) s on $(nproc) cores ($(uname -m); 1-minute load average $load when it started)"
