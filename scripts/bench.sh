#!/usr/bin/env bash
# The main job: benchmark MANER against the classical baselines on the small seeded `quick`
# suite with the shipped pretrained weights. Results go to results/quick/ (resumable).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
maner bench --suite quick --out results/quick "$@"
