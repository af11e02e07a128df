#!/usr/bin/env bash
# Quickstart, command 1: set up on a fresh machine, then run the main job on embedded defaults
# (for now `battle victim eval`; `battle demo` becomes the main job once it is shown to succeed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/battle victim eval "$@"
