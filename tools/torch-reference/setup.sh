#!/usr/bin/env bash
# The PyTorch reference of `covsim bench policy --torch vendor/torch-venv/bin/python`: a venv of
# its own with pinned packages from PyPI (about 3 GB with torch's CUDA wheels; the CPU is what
# is timed). Never needed by `make test`.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=vendor/torch-venv
if ! "$venv/bin/python" -c 'import torch, safetensors' 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet torch==2.15.0 safetensors==0.8.0 numpy==2.4.6
fi
"$venv/bin/python" -c 'import torch; print("torch", torch.__version__, "ready in '"$venv"'")'
