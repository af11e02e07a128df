#!/usr/bin/env bash
# Issue 3 benchmark: the intention policy (PEBBLE, cpu preset) on two opposite-behaviour targets
# and one manipulation target, with the learned reward and with the oracle (true) reward.
# Resumable: a killed run continues from its checkpoint and labels. JOBS=2 runs two at once.
# Usage: bash benchmarks/pbrl/run.sh [SEED]
set -euo pipefail
cd "$(dirname "$0")/../.."
SEED=${1:-0}
JOBS=${JOBS:-2}
OUT=benchmarks/pbrl/runs
mkdir -p "$OUT"
jobs=()
for target in "opposite faucet-close" "opposite drawer-open" "manipulation drawer-open"; do
  set -- $target
  for oracle in no-oracle oracle; do
    jobs+=("$1 $2 $oracle")
  done
done
run_one() {
  set -- $1
  local name="$1-$2-$3-seed$SEED"
  if [ -f "$OUT/$name/summary.json" ]; then echo "skip $name"; return; fi
  OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 .venv/bin/battle pbrl --scenario "$1" --task "$2" --preset cpu \
    --"$3" --seed "$SEED" --device cpu --out "$OUT/$name" --no-progress --json > "$OUT/$name.json" 2> "$OUT/$name.log" \
    && echo "done $name" || echo "FAILED $name"
}
export -f run_one
export OUT SEED
printf '%s\n' "${jobs[@]}" | xargs -P "$JOBS" -I{} bash -c 'run_one "{}"'
.venv/bin/python benchmarks/pbrl/summarize.py
