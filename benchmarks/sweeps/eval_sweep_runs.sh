#!/usr/bin/env bash
# Re-evaluate every finished run of a sweep folder on N fresh episodes of one eval seed (the
# final adversary against its victim; clean victim and random attack on the same episodes).
# Writes RUN/evalN-final.json and RUN/record-evalN-final.json; skips runs that already hold the
# record. Usage: bash benchmarks/sweeps/eval_sweep_runs.sh FOLDER [EPISODES=100] [SEED=2000]
set -euo pipefail
cd "$(dirname "$0")/../.."
folder=${1:?usage: eval_sweep_runs.sh FOLDER [EPISODES] [SEED]}
episodes=${2:-100}
seed=${3:-2000}
export OMP_NUM_THREADS=1
for run in "$folder"/*/; do
  run=${run%/}
  [ -f "$run/result.json" ] || continue
  [ -f "$run/record-eval$episodes-final.json" ] && continue
  echo "$(date +%T) $run" >&2
  .venv/bin/battle eval "$run" --episodes "$episodes" --seed "$seed" --no-progress \
    --record "$run/record-eval$episodes-final.json" --json > "$run/eval$episodes-final.json"
done
