#!/usr/bin/env bash
# Quickstart, command 1: set up on a fresh machine, then run the main job on embedded defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/battle victim eval "$@"
