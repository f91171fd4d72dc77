#!/usr/bin/env bash
# The test command: set up the environment (scripts/setup.sh), lint, then run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
ruff check .
python -m pytest "$@"
