#!/usr/bin/env bash
# Refit each run towards the intention its validation picked, then test it.
# For benchmarks/battle/PREFIX-seedS: reads the snapshot picked "by success" from
# benchmarks/battle/diag/seg50/select-intention-seedS-30ep-seed3000.json (written by
# select_intention.py RUN --first 90000 --episodes 30 --seed 3000: validation episodes,
# disjoint from the test seeds), runs `battle refit RUN --snapshot PICK --name refit-sel`
# (defaults otherwise: 10000 steps, action-space KL, victim std 0.1) and evaluates it on the
# issue's test (30 episodes, seed 1000) and on 100 other episodes (seed 2000):
# RUN/eval{30,100}-refit-sel.json, records RUN/record-eval{30,100}-refit-sel.json.
# Usage: bash benchmarks/battle/refit_selected.sh PREFIX 1 2 3 4
set -euo pipefail
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
prefix=$1; shift
for s in "$@"; do
  run=benchmarks/battle/$prefix-seed$s
  pick=$(python -c "import json,sys; print(json.load(open(sys.argv[1]))['pick']['success'])" \
    benchmarks/battle/diag/seg50/select-intention-seed$s-30ep-seed3000.json)
  echo "seed $s: refit towards the intention of snapshot $pick"
  battle refit "$run" --snapshot "$pick" --name refit-sel --no-progress --json > "$run/refit-sel.json"
  for n in 30 100; do
    seed=$([[ $n == 30 ]] && echo 1000 || echo 2000)
    battle eval "$run" --refit refit-sel --episodes $n --seed $seed --no-progress \
      --record "$run/record-eval$n-refit-sel.json" --json > "$run/eval$n-refit-sel.json"
  done
done
