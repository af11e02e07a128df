#!/usr/bin/env bash
# Re-evaluate every finished run of the reacher Table 2 sweep on 100 fresh episodes (eval
# seed 2000, the protocol of the demo runs in benchmarks/battle/README.md); skips runs that
# already hold record-eval100-final.json. Usage: bash benchmarks/sweeps/eval_reacher_ablations.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
export OMP_NUM_THREADS=1
for run in benchmarks/sweeps/table2_ablations_reacher_demo/*/; do
  run=${run%/}
  [ -f "$run/result.json" ] || continue
  [ -f "$run/record-eval100-final.json" ] && continue
  .venv/bin/battle eval "$run" --episodes 100 --seed 2000 \
    --record "$run/record-eval100-final.json" --json > "$run/eval100.json"
done
