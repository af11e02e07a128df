#!/usr/bin/env bash
# Base run of session 40's on-policy finish (benchmarks/battle/README.md, "Session 40"): the
# plain `--preset long` faucet-close command stopped at 120k env steps, so that the finish's
# own env steps (30k) keep the whole inside the 150k. Its first 120k steps are those of
# a 150k run of the same seed (tests/test_refit.py checks the equivalence on a tiny run).
#   for s in 16 17 18; do nohup bash benchmarks/battle/faucet_close_t120.sh $s \
#     > /tmp/t120-$s.log 2>&1 & done
# Re-running it on the same machine resumes a killed run.
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MUJOCO_GL=egl
seed=$1
run=benchmarks/battle/t120-faucet-close-seed$seed
bin=$(dirname "$0")/../../.venv/bin
if [[ ! -f $run/result.json ]]; then
  "$bin/battle" attack --scenario opposite --task faucet-close --preset long --steps 120000 \
    --seed "$seed" --device cpu --no-progress --out "$run"
fi
