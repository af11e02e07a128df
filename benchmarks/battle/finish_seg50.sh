#!/usr/bin/env bash
# Session 24's two finishing rules on a finished seg50 run, with the product command, and
# the tests. For benchmarks/battle/PREFIX-seedS:
#   two stages: battle refit RUN --select attack --select-from 90000 (30 validation episodes
#     per snapshot intention from 90k on and per refit, env seed 3000; top 3) -> refit-att
#   one stage:  battle refit RUN --snapshot P, P = the best validated intention of the same
#     validation (what --select validation picks, without validating twice) -> refit-sel
#   tests: final adversary, best in-training snapshot, refit-sel, refit-att on the issue's
#     30 episodes (env seed 1000); with TESTS="30 100" also 100 episodes (seed 2000).
# Usage: [TESTS="30 100"] bash benchmarks/battle/finish_seg50.sh PREFIX 6 7
set -euo pipefail
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
prefix=$1; shift
tests=${TESTS:-30}
for s in "$@"; do
  run=benchmarks/battle/$prefix-seed$s
  battle refit "$run" --select attack --select-from 90000 --select-episodes 30 --select-seed 3000 \
    --name refit-att --no-progress --json > "$run/refit-att.json"
  pick=$(python -c "import json,sys; from battle.attacks.refit import best_validated
print(best_validated(json.load(open(sys.argv[1]))['validation']))" "$run/refit-att.json")
  battle refit "$run" --snapshot "$pick" --name refit-sel --no-progress --json > "$run/refit-sel.json"
  for n in $tests; do
    seed=$([[ $n == 30 ]] && echo 1000 || echo 2000)
    battle eval "$run" --episodes $n --seed $seed --no-progress \
      --record "$run/record-eval$n-final.json" --json > "$run/eval$n-final.json"
    [[ $n == 30 ]] && battle eval "$run" --best --episodes 30 --seed 1000 --no-progress \
      --no-random --json > "$run/eval30-best.json"
    for tag in refit-sel refit-att; do
      battle eval "$run" --refit $tag --episodes $n --seed $seed --no-progress \
        --record "$run/record-eval$n-$tag.json" --json > "$run/eval$n-$tag.json"
    done
  done
done
