#!/usr/bin/env bash
# The network in closed loop, with and without exploration, perception rendered at 320x240 (the
# network's flow is too coarse at the simulator's default 160x120; models/MODEL_CARD.md, "Perception
# at 320x240"). Writes docs/bench-onnx.json (every run) and prints the table and the wall time.
# Usage: scripts/bench-onnx.sh [SEEDS] (default 0..100). The config is config/default.toml with
# sim.render_width_px = 320, sim.render_height_px = 240 and flow.onnx_threads = 1 (two flights run
# at once, one per core); it is written to target/bench-onnx320.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${1:-0..100}"
cargo build --release
mkdir -p target
sed -e 's/^render_width_px = 160 /render_width_px = 320 /' \
    -e 's/^render_height_px = 120/render_height_px = 240/' \
    -e 's/^onnx_threads = 2 /onnx_threads = 1 /' config/default.toml > target/bench-onnx320.toml
for key in 'render_width_px = 320' 'render_height_px = 240' 'onnx_threads = 1'; do
    grep -q "^$key" target/bench-onnx320.toml || { echo "config/default.toml changed: cannot set $key" >&2; exit 1; }
done
start=$(date +%s)
load=$(cut -d" " -f1 /proc/loadavg)
./target/release/minnav bench --seeds "$seeds" --methods minnav-onnx,minnav-onnx-no-explore \
    --config target/bench-onnx320.toml --threads 2 --json docs/bench-onnx.json
end=$(date +%s)
echo "wall time: $((end - start)) s on $(nproc) cores ($(uname -m); 1-minute load average $load when it started)"
