#!/usr/bin/env bash
# Session 40's on-policy finish (benchmarks/battle/README.md, "Session 40") on one
# faucet-close run of `--preset long`: from the run's state at 120k env steps, DAgger towards
# the averaged intention (`battle refit --rollout-steps 30000`: 30k env steps of rollouts of
# the attacked victim, no label), so 150k env steps and 5000 labels in all; then the issue's
# test (30 episodes, env seed 1000, with the clean victim and the random attack), the
# as-trained 120k adversary on the same 30, and the 100 other episodes (env seed 2000).
# Usage: bash benchmarks/battle/faucet_close_onpolicy.sh SEED [PREFIX]
#   PREFIX t120 (default: the 120k runs of faucet_close_t120.sh) or lnv (a 150k run of
#   faucet_close_long.sh, whose first 120k steps are the 120k run's).
# Writes RUN/onpolicy/ (the adversary), RUN/onpolicy.json, RUN/eval{30,100}-onpolicy.json,
# RUN/eval30-snap120000.json and their record-*.json copies; afterwards
#   python benchmarks/battle/summarise_evals.py t120-faucet-close --tag onpolicy SEEDS
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MUJOCO_GL=egl
seed=$1; prefix=${2:-t120}
run=benchmarks/battle/$prefix-faucet-close-seed$seed
bin=$(dirname "$0")/../../.venv/bin
if [[ ! -f $run/onpolicy.json ]]; then
  "$bin/battle" refit "$run" --snapshot 120000 --states-until 120000 --intention target \
    --steps 10000 --rollout-steps 30000 --name onpolicy --no-progress --json > "$run/onpolicy.json.part"
  mv "$run/onpolicy.json.part" "$run/onpolicy.json"
fi
evaluate() {  # NAME EPISODES ENV_SEED ARGS...
  local name=$1 n=$2 env_seed=$3; shift 3
  [[ -f $run/eval$n-$name.json ]] && return
  "$bin/battle" eval "$run" "$@" --episodes "$n" --seed "$env_seed" --no-progress \
    --record "$run/record-eval$n-$name.json" --json > "$run/eval$n-$name.json.part"
  mv "$run/eval$n-$name.json.part" "$run/eval$n-$name.json"
}
evaluate onpolicy 30 1000 --refit onpolicy
evaluate snap120000 30 1000 --snapshot 120000 --no-random
evaluate onpolicy 100 2000 --refit onpolicy --no-random
