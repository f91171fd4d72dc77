#!/usr/bin/env bash
# Create (or reuse) a virtual environment in .venv and install the package with its extras.
# Idempotent: a second run only re-installs the package itself.
#
# PyTorch is installed first, as PyTorch's install guide gives it for CPU machines: from
# PyTorch's own CPU wheel index (MANER_TORCH_INDEX, default https://download.pytorch.org/whl/cpu),
# so that pip does not pull the multi-GB CUDA build. The index is probed first (5 s timeout, no
# retries); where it is unreachable the plain spec torch==$MANER_TORCH_VERSION is installed from
# the configured indexes instead (a local wheel store, or PyPI: a CUDA build on Linux).
# MANER_TORCH_SPEC overrides both and is installed as given (e.g. MANER_TORCH_SPEC=torch on a
# GPU machine; CI sets MANER_TORCH_SPEC=torch==2.13.0 so that it never probes).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
TORCH_VERSION=${MANER_TORCH_VERSION:-2.13.0}
TORCH_INDEX=${MANER_TORCH_INDEX:-https://download.pytorch.org/whl/cpu}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip

# Exit 0 when the CPU wheel index answers with a torch page within 5 s (no retries).
probe_torch_index() {
  python - "$1" <<'PYEOF'
import sys
import urllib.request

url = sys.argv[1].rstrip("/") + "/torch/"
try:
    with urllib.request.urlopen(url, timeout=5) as response:
        sys.exit(0 if response.status == 200 else 1)
except Exception as exc:  # unreachable, DNS failure, timeout, HTTP error
    print(f"setup.sh: {url} unreachable ({type(exc).__name__}: {exc})", file=sys.stderr)
    sys.exit(1)
PYEOF
}

if ! python -c "import torch" 2>/dev/null; then
  if [ -n "${MANER_TORCH_SPEC:-}" ]; then
    echo "setup.sh: installing ${MANER_TORCH_SPEC} (MANER_TORCH_SPEC)"
    python -m pip install -q "${MANER_TORCH_SPEC}"
  elif probe_torch_index "$TORCH_INDEX"; then
    echo "setup.sh: installing the CPU build torch==${TORCH_VERSION} from ${TORCH_INDEX}"
    python -m pip install -q --index-url "$TORCH_INDEX" "torch==${TORCH_VERSION}"
  else
    echo "setup.sh: CPU wheel index unreachable; installing torch==${TORCH_VERSION} from the" \
         "configured indexes (on PyPI for Linux that is the CUDA build)" >&2
    python -m pip install -q "torch==${TORCH_VERSION}"
  fi
fi
python -m pip install -q -e ".[dev,ray,video]"
