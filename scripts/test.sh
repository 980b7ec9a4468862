#!/usr/bin/env bash
# Set up (scripts/setup.sh) and run the default test suite (slow tests excluded).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. "${VENV:-.venv}/bin/activate"
python -m pytest -q "$@"
