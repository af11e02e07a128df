#!/usr/bin/env bash
# Quickstart, command 2: set up on a fresh machine, then lint, type-check and run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check src tests benchmarks
.venv/bin/ruff format --check src tests benchmarks
.venv/bin/mypy
# pytest runs one process per core (pyproject's addopts): one BLAS/OpenMP thread in each
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
exec .venv/bin/pytest "$@"
