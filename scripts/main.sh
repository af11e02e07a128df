#!/usr/bin/env bash
# Quickstart, command 1: set up on a fresh machine, then run the main job on embedded defaults:
# `battle demo` (BATTLE on the shipped door-unlock victim, target: lock the door).
# `bash scripts/main.sh victim` runs the earlier main job, `battle victim eval`, instead;
# any other arguments go to `battle demo`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ "${1:-}" = "victim" ]; then
  shift
  exec .venv/bin/battle victim eval "$@"
fi
exec .venv/bin/battle demo "$@"
