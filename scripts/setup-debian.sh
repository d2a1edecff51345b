#!/usr/bin/env bash
# Installs what MinNav needs to build on Debian 12: a C toolchain, clang (for the OpenCV
# bindings) and OpenCV 4.6 from Debian. Rust comes from rustup (https://rustup.rs).
set -euo pipefail
need=()
for p in build-essential pkg-config clang libclang-dev libopencv-dev; do
    dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
if [ ${#need[@]} -gt 0 ]; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo not found. Install Rust with rustup (https://rustup.rs), then rerun." >&2
    exit 1
fi
