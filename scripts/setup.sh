#!/usr/bin/env bash
# Create .venv (if missing) with the pinned CPU torch and battle in editable mode, plus dev tools.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
if ! .venv/bin/python -c "import battle, torch, pytest, xdist, ray, sklearn, hypothesis, transformers, minari, h5py" >/dev/null 2>&1; then
  .venv/bin/pip install -q --upgrade pip
  # The pinned CPU build first: an open-ended torch requirement would pull a multi-GB CUDA build.
  .venv/bin/pip install -q torch==2.13.0
  .venv/bin/pip install -q -e ".[dev]"
fi
# The labelling page's browser test (tests/test_labeller.py) drives Debian's chromium with
# Playwright; without them that test skips, saying why. Best effort: never fails the setup.
if [ ! -x /usr/bin/chromium ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
    --no-install-recommends chromium) >/dev/null 2>&1 || echo "setup: no chromium (browser test skips)"
fi
if ! .venv/bin/python -c "import playwright" >/dev/null 2>&1; then
  .venv/bin/pip install -q playwright >/dev/null 2>&1 || echo "setup: no playwright (browser test skips)"
fi
