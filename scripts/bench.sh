#!/usr/bin/env bash
# Runs the benchmark suite and writes docs/BENCHMARKS.md (table, command, wall time) and
# docs/bench.json (every run). Usage: [METHODS=a,b,...] scripts/bench.sh [SEEDS] (default: every
# method, seeds 0..100).
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${1:-0..100}"
methods="${METHODS:-depth-baseline,minnav-oracle,minnav-oracle-no-explore,minnav-dis,minnav-dis-no-explore}"
cargo build --release
start=$(date +%s)
load=$(cut -d" " -f1 /proc/loadavg)
./target/release/minnav bench --seeds "$seeds" --methods "$methods" --json docs/bench.json --markdown /tmp/minnav-bench-table.md
end=$(date +%s)
# What follows the generated part (the paragraphs after the table, the sections: renderer and
# flow speed, ...) is kept as it is.
marker='the depth planner); scores use modelled latency in virtual time and do not depend on it.'
rest=""
if [ -f docs/BENCHMARKS.md ]; then
    if grep -qF "$marker" docs/BENCHMARKS.md; then
        rest=$(awk -v m="$marker" 'found { print } index($0, m) { found = 1 }' docs/BENCHMARKS.md | sed '/./,$!d')
    else
        rest=$(sed -n '/^## /,$p' docs/BENCHMARKS.md)
    fi
fi
{
    echo "# Benchmarks"
    echo
    echo "Closed-loop simulator, seeds $seeds (one static, one gap and one dynamic motif per scene, in"
    echo "random order), perception rendered at $(grep -E '^render_width_px' config/default.toml | grep -oE '[0-9]+')x$(grep -E '^render_height_px' config/default.toml | grep -oE '[0-9]+') px. Produced by:"
    echo
    echo '```sh'
    if [ -n "${METHODS:-}" ]; then echo "METHODS=$methods scripts/bench.sh $seeds"; else echo "scripts/bench.sh $seeds"; fi
    echo "# = minnav bench --seeds $seeds --methods $methods --json docs/bench.json"
    echo '```'
    echo
    echo "Wall time: $((end - start)) s on $(nproc) cores ($(uname -m); 1-minute load average $load when it"
    echo "started: other work on the machine slows it). Every run is in \`docs/bench.json\`."
    echo
    cat /tmp/minnav-bench-table.md
    echo
    echo "Path length increase is the mean over the scenes that both the method and the depth baseline"
    echo "completed. Compute ms/frame is this machine's wall time for flow + detector + free space (or"
    echo "$marker"
    if [ -n "$rest" ]; then
        echo
        echo "$rest"
    fi
} > docs/BENCHMARKS.md.new
mv docs/BENCHMARKS.md.new docs/BENCHMARKS.md
cat docs/BENCHMARKS.md
