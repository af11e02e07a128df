#!/usr/bin/env bash
# The finishing phase inside the 150k-step budget: train T steps, spend the other 150k - T
# env steps on choosing the intention, refit, test. Declared (git history) before any run
# was scored with it; see benchmarks/battle/README.md, "Session 25".
# A run of 150k steps is used as its T-step run: nothing in training depends on --steps but
# the loop's length (tests/test_refit.py checks the snapshots and replay of a run's first
# steps against a shorter run's), so the snapshots up to T and the replay's first T states
# are exactly what a T-step run would have written.
#   b120: T = 120k; validate the intentions of 95k..120k (6 snapshots x 10 episodes = 30k
#         env steps), refit towards the best (one stage).
#   b100: T = 100k; validate 70k..100k (7 x 10 episodes = 35k), refit towards the top 3 and
#         keep the one whose attack validates best (3 x 10 episodes = 15k; two stages).
# Validation episodes start at env seed 3000; the tests are the (30 episodes, seed
# 1000) and 100 other episodes (seed 2000): RUN/eval{30,100}-VARIANT.json and records
# (TESTS=30: the 30 only).
# Usage: [TESTS=30] bash benchmarks/battle/refit_budget.sh b120|b100 PREFIX 1 2 3
set -euo pipefail
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
variant=$1 prefix=$2; shift 2
case $variant in
  b120) opts=(--select validation --select-from 95000 --select-until 120000 --states-until 120000) ;;
  b100) opts=(--select attack --select-top 3 --select-from 70000 --select-until 100000 --states-until 100000) ;;
  *) echo "variant must be b120 or b100" >&2; exit 2 ;;
esac
for s in "$@"; do
  run=benchmarks/battle/$prefix-seed$s
  battle refit "$run" "${opts[@]}" --select-episodes 10 --select-seed 3000 --name "refit-$variant" \
    --no-progress --json > "$run/refit-$variant.json"
  for n in ${TESTS:-30 100}; do
    seed=$([[ $n == 30 ]] && echo 1000 || echo 2000)
    battle eval "$run" --refit "refit-$variant" --episodes $n --seed $seed --no-progress \
      --record "$run/record-eval$n-refit-$variant.json" --json > "$run/eval$n-refit-$variant.json"
  done
  python -c "import json,sys; r=json.load(open(sys.argv[1])); print('seed', sys.argv[2], 'picked', r['source_step'], 'selection env steps', r['selection_env_steps'])" "$run/refit-$variant.json" "$s"
done
