#!/usr/bin/env bash
# Session 39's finishing phase on one finished faucet-close run of `--preset long`
# (faucet_close_long.sh): the run's final adversary refitted offline towards the run's
# averaged intention (the Polyak target the adversary was trained towards; no env step, no
# label), then the test (30 episodes, env seed 1000) and the 100 other episodes
# (env seed 2000), with recorded copies for benchmarks/results.
# Usage: bash benchmarks/battle/faucet_close_finish.sh SEED [STEPS]
# Writes RUN/finish/ (the adversary), RUN/finish.json, RUN/eval{30,100}-finish.json and
# RUN/record-eval{30,100}-finish.json (no random attack: faucet_close_long.sh's tests give it on
# the same episodes; seeds 10-12 were run before --no-random was added); afterwards
#   python benchmarks/battle/summarise_evals.py lnv-faucet-close --tag finish SEEDS
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MUJOCO_GL=egl
seed=$1; steps=${2:-10000}
run=benchmarks/battle/lnv-faucet-close-seed$seed
bin=$(dirname "$0")/../../.venv/bin
"$bin/battle" refit "$run" --intention target --steps "$steps" --name finish --no-progress \
  --json > "$run/finish.json"
for n in 30 100; do
  env_seed=$([[ $n == 30 ]] && echo 1000 || echo 2000)
  "$bin/battle" eval "$run" --refit finish --episodes $n --seed "$env_seed" --no-random --no-progress \
    --record "$run/record-eval$n-finish.json" --json > "$run/eval$n-finish.json.part"
  mv "$run/eval$n-finish.json.part" "$run/eval$n-finish.json"
done
