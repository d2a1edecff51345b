#!/usr/bin/env bash
# Creates .venv-train (ignored by git) with what the training side needs: PyTorch (PyPI's build,
# which bundles CUDA: a download of about 3 GB; it trains on CPU too), numpy, pillow, onnx and
# onnxruntime (to check the export). Kept apart from .venv and scripts/setup-debian.sh, so the
# Rust build, its tests and CI never need torch.
#
#   scripts/train/setup.sh            # create or complete .venv-train
#   .venv-train/bin/python scripts/train/test_smoke.py
set -euo pipefail
root="$(cd "$(dirname "$0")/../.." && pwd)"
venv="$root/.venv-train"
pins=(torch==2.15.0 numpy==2.4.6 pillow==12.3.0 onnx==1.23.1 onnxruntime==1.30.0)
if ! command -v python3 >/dev/null 2>&1; then
    echo "error: python3 not found. Install python3 and python3-venv (scripts/setup-debian.sh does), then rerun." >&2
    exit 1
fi
if ! "$venv/bin/python" -c "import torch, numpy, PIL, onnx, onnxruntime" >/dev/null 2>&1; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q "${pins[@]}"
fi
"$venv/bin/python" -c "import torch, onnx, onnxruntime; print('torch', torch.__version__, '| onnx', onnx.__version__, '| onnxruntime', onnxruntime.__version__)"
