#!/usr/bin/env bash
# Fresh-episode tests of finished faucet-close runs benchmarks/battle/PREFIX-seedS:
# 30 episodes (seed 1000) of the final adversary and of the best in-training snapshot, and
# 100 other episodes (seed 2000) of the final adversary.
# With --average N: the same 30 and 100 episodes of the adversary averaged over the snapshots
# of the run's last N steps (battle eval --average N) instead, into eval30-avgN.json and
# eval100-avgN.json (records record-eval30-avgN.json, record-eval100-avgN.json).
# With --refit: `battle refit RUN` (its defaults: 10000 steps, action-space KL with victim std
# 0.1, the final intention; skipped where RUN/refit/ exists) and the same 30 and 100 episodes
# of the refit adversary into eval30-refit.json and eval100-refit.json (records likewise).
# Usage: bash benchmarks/battle/eval_faucet_close_demo150k.sh [--prefix PREFIX] [--average N | --refit] 1 2 3
# (default PREFIX demo150k-faucet-close)
set -euo pipefail
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
prefix=demo150k-faucet-close
average=0
if [[ "${1:-}" == "--prefix" ]]; then prefix=$2; shift 2; fi
refit=0
if [[ "${1:-}" == "--average" ]]; then average=$2; shift 2; fi
if [[ "${1:-}" == "--refit" ]]; then refit=1; shift; fi
for s in "$@"; do
  run=benchmarks/battle/$prefix-seed$s
  if [[ "$refit" == 1 ]]; then
    [[ -f "$run/refit/adversary.safetensors" ]] || battle refit "$run" --no-progress
    for n in 30 100; do
      seed=$([[ $n == 30 ]] && echo 1000 || echo 2000)
      battle eval "$run" --refit refit --episodes $n --seed $seed --no-progress \
        --record "$run/record-eval$n-refit.json" --json > "$run/eval$n-refit.json"
    done
    continue
  fi
  if [[ "$average" != 0 ]]; then
    for n in 30 100; do
      seed=$([[ $n == 30 ]] && echo 1000 || echo 2000)
      battle eval "$run" --average "$average" --episodes $n --seed $seed --no-progress \
        --record "$run/record-eval$n-avg$average.json" --json > "$run/eval$n-avg$average.json"
    done
    continue
  fi
  battle eval "$run" --episodes 30 --seed 1000 --no-progress --record "$run/record-eval30-final.json" --json > "$run/eval30-final.json"
  battle eval "$run" --best --episodes 30 --seed 1000 --no-progress --json > "$run/eval30-best.json"
  battle eval "$run" --episodes 100 --seed 2000 --no-progress --record "$run/record-eval100-final.json" --json > "$run/eval100-final.json"
done
