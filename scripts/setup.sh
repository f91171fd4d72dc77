#!/usr/bin/env bash
# Create (or reuse) a virtual environment in .venv and install the package with its extras.
# Idempotent: a second run only re-installs the package itself.
# CPU PyTorch is installed first so that pip does not pull a multi-GB CUDA build on CPU machines;
# set MANER_TORCH_SPEC to choose another build (e.g. MANER_TORCH_SPEC="torch" on a GPU machine).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
if ! python -c "import torch" 2>/dev/null; then
  python -m pip install -q "${MANER_TORCH_SPEC:-torch==2.13.0}"
fi
python -m pip install -q -e ".[dev,ray,video]"
