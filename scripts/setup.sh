#!/usr/bin/env bash
# Create .venv (or reuse it) and install ACIL with its test extras, torch first.
#   TORCH_SPEC   torch requirement to install first (default torch==2.13.0, the CPU build on
#                the project's machines; set e.g. TORCH_SPEC=torch for your own CUDA build)
#   VENV         virtual environment folder (default .venv)
#   ACIL_CONSTRAINTS  a pip constraints file to install exact versions, e.g.
#                constraints/results.txt (the versions behind docs/results); default: none, the
#                newest versions pyproject.toml allows
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${VENV:-.venv}
TORCH_SPEC=${TORCH_SPEC:-torch==2.13.0}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
. "$VENV/bin/activate"
python -m pip install --quiet --upgrade pip
# torch before anything that depends on it, so that pip does not pick a multi-GB CUDA build
CONSTRAINTS=()
[ -n "${ACIL_CONSTRAINTS:-}" ] && CONSTRAINTS=(-c "$ACIL_CONSTRAINTS")
python -c "import torch" 2>/dev/null || python -m pip install --quiet "${CONSTRAINTS[@]}" "$TORCH_SPEC"
python -m pip install --quiet "${CONSTRAINTS[@]}" -e ".[test]"
python -c "import acgym, torch; print(f'acil {acgym.__version__} with torch {torch.__version__}')"
