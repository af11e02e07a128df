#!/usr/bin/env bash
# 30 fresh episodes (seed 1000) for each finished demo150k faucet-close run: the final
# adversary and the best in-training snapshot. Usage: bash benchmarks/battle/eval_faucet_close_demo150k.sh 1 2 3
set -euo pipefail
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
for s in "$@"; do
  run=benchmarks/battle/demo150k-faucet-close-seed$s
  battle eval "$run" --episodes 30 --seed 1000 --no-progress --record "$run/record-eval30-final.json" --json > "$run/eval30-final.json"
  battle eval "$run" --best --episodes 30 --seed 1000 --no-progress --json > "$run/eval30-best.json"
done
