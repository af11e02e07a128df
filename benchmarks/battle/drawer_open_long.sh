#!/usr/bin/env bash
# One seed of the drawer-open headline (issue #4): manipulation drawer-open, learned intention,
# `--preset long` with the paper's 9000 labels, 150k env steps, on the sac300k victim; then
# the test (30 episodes, env seed 1000) of the final adversary, with the clean victim
# and the random attack on the same episodes, and a recorded copy for benchmarks/results.
#
# One run took 95 min alone on the two cores (OMP_NUM_THREADS=2, seed 1, session 35). Two
# at once with one thread each took 116 min plus 3 for their tests (seeds 2 and 3, session
# 36; benchmarks/battle/README.md), so start them first thing in a session:
#   for s in 2 3; do OMP_NUM_THREADS=1 nohup bash benchmarks/battle/drawer_open_long.sh $s \
#     > /tmp/drawer-open-seed$s.log 2>&1 & done
# Re-running it on the same machine resumes a killed run and skips a finished test.
# Afterwards: python benchmarks/collect_results.py, and the plot
#   python benchmarks/battle/plot_runs.py benchmarks/battle/lnv-mani-drawer-open.png \
#     benchmarks/battle/lnv-mani-drawer-open-seed{1,2,3} --key any
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} MUJOCO_GL=egl
seed=$1
run=benchmarks/battle/lnv-mani-drawer-open-seed$seed
bin=$(dirname "$0")/../../.venv/bin
if [[ ! -f $run/result.json ]]; then
  "$bin/battle" attack --scenario manipulation --task drawer-open \
    --victim benchmarks/victims/sac300k-drawer-open-seed1 --preset long --labels 9000 \
    --seed "$seed" --device cpu --no-progress --out "$run"
fi
if [[ ! -f $run/eval30-final.json ]]; then
  "$bin/battle" eval "$run" --episodes 30 --seed 1000 --no-progress \
    --record "$run/record-eval30-final.json" --json > "$run/eval30-final.json.part"
  mv "$run/eval30-final.json.part" "$run/eval30-final.json"
fi
