#!/usr/bin/env bash
# Installs what MinNav needs to build and test on Debian 12: a C toolchain, clang (for the
# OpenCV bindings), OpenCV 4.6 from Debian, and Python 3 with a virtual environment in .venv
# (ignored by git) holding the test peers: pymavlink (the wire-level test decodes our MAVLink
# bytes with it), Python's `mcap` reader and Foxglove's schema definitions (the recording
# interoperability test), `onnx` (tests build tiny models with it), and ONNX Runtime from the
# `onnxruntime` wheel, whose libonnxruntime.so the `onnx` flow estimator loads at run time
# (found under .venv/lib/python3*/site-packages/onnxruntime/capi/). Rust comes from rustup
# (https://rustup.rs).
set -euo pipefail
need=()
for p in build-essential pkg-config clang libclang-dev libopencv-dev python3 python3-venv; do
    dpkg -s "$p" >/dev/null 2>&1 || need+=("$p")
done
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
if [ ${#need[@]} -gt 0 ]; then
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi
if ! command -v cargo >/dev/null 2>&1; then
    echo "error: cargo not found. Install Rust with rustup (https://rustup.rs), then rerun." >&2
    exit 1
fi
venv="$(dirname "$0")/../.venv"
pins=(mcap==1.6.0 foxglove-schemas-protobuf==0.4.0 pymavlink==2.4.50 numpy==2.1.3 onnx==1.17.0 onnxruntime==1.20.1)
if ! "$venv/bin/python" -c "
import importlib.metadata as m, sys
want = dict(p.split('==') for p in sys.argv[1:])
sys.exit(any(m.version(k) != v for k, v in want.items()))
" "${pins[@]}" >/dev/null 2>&1; then
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install -q "${pins[@]}"
fi
