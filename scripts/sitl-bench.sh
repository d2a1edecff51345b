#!/usr/bin/env bash
# Bench test against ArduPilot SITL: starts the ArduCopter SITL binary you built with
# ArduPilot's own instructions (path in ARDUCOPTER_SITL), flies a scenario with `minnav sitl`
# and prints the outcome: a line `success` or `failure <reason>`. Exit status 0 on success.
#
#   ARDUCOPTER_SITL=/path/to/ardupilot/build/sitl/bin/arducopter scripts/sitl-bench.sh [SCENARIO.toml | SEED] [MINNAV SITL OPTIONS...]
#
# Options after the scenario go to `minnav sitl`, e.g. `--record flight.mcap`.
#
# Optional: ARDUCOPTER_DEFAULTS (parameter files, comma-separated, later ones win; default:
# Tools/autotest/default_params/copter.parm of the tree the binary was built in, then
# config/arducopter-dodge.parm, the Guided limits MinNav's vehicle model assumes), SITL_SPEEDUP
# (default 1), SITL_INSTANCE (default 0, MAVLink on TCP 5760 + 10 * instance), MINNAV_CONFIG
# (a minnav config file; default: the built-in config/default.toml). This script never builds
# ArduPilot.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${ARDUCOPTER_SITL:-}" ]; then
    echo "error: set ARDUCOPTER_SITL to the arducopter SITL binary (built per ArduPilot's instructions: ./waf configure --board sitl && ./waf copter)" >&2
    exit 2
fi
if [ ! -x "$ARDUCOPTER_SITL" ]; then
    echo "error: ARDUCOPTER_SITL=$ARDUCOPTER_SITL is not an executable file" >&2
    exit 2
fi
arg="${1:-0}"
shift || true
defaults="${ARDUCOPTER_DEFAULTS:-$(cd "$(dirname "$ARDUCOPTER_SITL")/../../.." 2>/dev/null && pwd)/Tools/autotest/default_params/copter.parm,$PWD/config/arducopter-dodge.parm}"
IFS=, read -r -a files <<< "$defaults"
for f in "${files[@]}"; do
    if [ ! -f "$f" ]; then
        echo "error: no SITL parameter file at $f; set ARDUCOPTER_DEFAULTS to ArduPilot's Tools/autotest/default_params/copter.parm (then, comma-separated, config/arducopter-dodge.parm)" >&2
        exit 2
    fi
done
instance="${SITL_INSTANCE:-0}"
port=$((5760 + 10 * instance))
speedup="${SITL_SPEEDUP:-1}"
cargo build --release
work="$(mktemp -d)"
sitl_pid=""
cleanup() {
    if [ -n "$sitl_pid" ]; then kill "$sitl_pid" 2>/dev/null || true; wait "$sitl_pid" 2>/dev/null || true; fi
    rm -rf "$work"
}
trap cleanup EXIT
# SITL exits when its parent dies; this shell stays alive as its parent until the flight ends.
# --serial0 tcp:0 boots at once instead of waiting for a client.
(cd "$work" && exec "$ARDUCOPTER_SITL" --model quad --speedup "$speedup" -I "$instance" \
    --defaults "$defaults" --serial0 tcp:0 > "$work/sitl.log" 2>&1) &
sitl_pid=$!
echo "SITL $ARDUCOPTER_SITL (pid $sitl_pid), MAVLink on tcp:127.0.0.1:$port, log $work/sitl.log"
if [ -f "$arg" ]; then
    scen=(--scenario "$arg")
else
    scen=(--seed "$arg")
fi
set +e
cfg=()
if [ -n "${MINNAV_CONFIG:-}" ]; then
    cfg=(--config "$MINNAV_CONFIG")
fi
./target/release/minnav "${cfg[@]}" sitl "${scen[@]}" --arm-and-takeoff --connection "tcpout:127.0.0.1:$port" --wait-s 180 "$@"
rc=$?
set -e
exit $rc
