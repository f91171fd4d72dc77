#!/usr/bin/env bash
# MANER's weights from one seed: generate data -> train pick, feas, qual -> quality on the
# validation split -> export with sidecars (maner_agents.maner.commands.recipe). Resumable:
# re-running the same command continues where it stopped.
#
#   scripts/train_weights.sh --seed 0 --out runs/recipe-0                  # cpu preset
#   scripts/train_weights.sh --seed 0 --out runs/recipe-0 --export maner_agents/weights
#   scripts/train_weights.sh --seed 0 --out runs/small --envs 100 --epochs 4   # smaller
#
# Every option: python -m maner_agents.maner.commands recipe --help
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -f .venv/bin/activate ]; then
    . .venv/bin/activate
fi
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}"
exec python -m maner_agents.maner.commands recipe "$@"
