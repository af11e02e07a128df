#!/usr/bin/env bash
# Create .venv (if missing) with the pinned CPU torch and battle in editable mode, plus dev tools.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import battle, torch, pytest, xdist, ray, sklearn" >/dev/null 2>&1; then
  .venv/bin/pip install -q --upgrade pip
  # The pinned CPU build first: an open-ended torch requirement would pull a multi-GB CUDA build.
  .venv/bin/pip install -q torch==2.13.0
  .venv/bin/pip install -q -e ".[dev]"
fi
