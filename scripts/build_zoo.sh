#!/usr/bin/env bash
# Rebuild the shipped victim zoo: the cpu recipe (BC warm start + SAC fine-tune) for each task,
# then a 50-episode evaluation written into the model card. Skips tasks that already have a card.
# Usage: bash scripts/build_zoo.sh [TASK ...]   (JOBS=2 runs two tasks at once)
set -euo pipefail
cd "$(dirname "$0")/.."
ZOO=src/battle/victims/zoo
TASKS=${*:-door-lock door-unlock drawer-open drawer-close faucet-open faucet-close window-open window-close}
JOBS=${JOBS:-2}
train_one() {
  local task=$1
  if [ -f "$ZOO/$task/card.json" ]; then echo "skip $task (has a card)"; return; fi
  OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 .venv/bin/battle victim train --preset cpu --task "$task" \
    --seed 0 --device cpu --out "$ZOO/$task" --no-progress > "$ZOO/$task.log" 2>&1 \
    && rm -f "$ZOO/$task.log" && echo "done $task" || echo "FAILED $task (see $ZOO/$task.log)"
}
export -f train_one
export ZOO
printf '%s\n' $TASKS | xargs -P "$JOBS" -I{} bash -c 'train_one {}'
