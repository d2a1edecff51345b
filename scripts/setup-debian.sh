#!/usr/bin/env bash
# Installs what MinNav needs to build and test on Debian 12: a C toolchain, clang (for the
# OpenCV bindings), OpenCV 4.6 from Debian, Python 3 with pymavlink (the wire-level test decodes
# our MAVLink bytes with it). Rust comes from rustup (https://rustup.rs).
set -euo pipefail
need=()
for p in build-essential pkg-config clang libclang-dev libopencv-dev; do
    dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
command -v python3 >/dev/null 2>&1 || need+=(python3)
python3 -m pip --version >/dev/null 2>&1 || need+=(python3-pip)
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
if [ ${#need[@]} -gt 0 ]; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
if ! python3 -c "import pymavlink" >/dev/null 2>&1; then
    # Debian's own Python refuses system-wide pip installs (PEP 668): install for this user.
    python3 -m pip install --quiet pymavlink \
        || python3 -m pip install --quiet --user --break-system-packages pymavlink
fi
if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo not found. Install Rust with rustup (https://rustup.rs), then rerun." >&2
    exit 1
fi
