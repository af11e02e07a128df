#!/usr/bin/env bash
# One seed of the faucet-close headline (issue #4): opposite faucet-close (faucet-open victim),
# learned intention, the plain `--preset long` (5000 labels, 150k env steps, action-space KL),
# then the test (30 episodes, env seed 1000, with the clean victim and the random
# attack on the same episodes) and the 100 other episodes (env seed 2000), each with a
# recorded copy for benchmarks/results. The same command as sessions 28-30 (seeds 3-8).
#
# Session 38 ran seeds 10, 11 and 12 (never run with any config before) side by side at one
# thread each, decided before any of them started: every one counts, and the preset's
# faucet-close figure becomes the mean over all nine seeds run with it (3-8 and 10-12),
# whatever they give. Outcome: 100%, 76.7% and 33.3% on the 30 test episodes, so 83.0% over the
# nine seeds (benchmarks/battle/README.md, "Session 38"). Three at once took 120-124 min a run:
#   for s in 10 11 12; do nohup bash benchmarks/battle/faucet_close_long.sh $s \
#     > /tmp/long$s.log 2>&1 & done
# Re-running it on the same machine resumes a killed run and skips a finished test.
# Afterwards: python benchmarks/collect_results.py and
#   python benchmarks/battle/summarise_evals.py lnv-faucet-close 4 5 6 7 3 8 10 11 12
#
# Optional: OVERRIDE (passed to --override) and PREFIX (run folder prefix, default
# lnv-faucet-close), for example session 44's report seeds of intention_follow:
#   PREFIX=follow-faucet-close OVERRIDE=intention_follow=0.003 bash $0 22
# BEST=1 also scores the snapshot with the best in-training evaluation (battle eval --best) on
# the same 30 test episodes (eval30-best.json; session 47's declared report seeds 25-27), before
# the 100 other episodes.
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MUJOCO_GL=egl
seed=$1
run=benchmarks/battle/${PREFIX:-lnv-faucet-close}-seed$seed
extra=()
if [[ -n ${OVERRIDE:-} ]]; then extra=(--override "$OVERRIDE"); fi
bin=$(dirname "$0")/../../.venv/bin
if [[ ! -f $run/result.json ]]; then
  "$bin/battle" attack --scenario opposite --task faucet-close --preset long --seed "$seed" \
    --device cpu --no-progress "${extra[@]}" --out "$run"
fi
if [[ ! -f $run/eval30-final.json ]]; then
  "$bin/battle" eval "$run" --episodes 30 --seed 1000 --no-progress \
    --record "$run/record-eval30-final.json" --json > "$run/eval30-final.json.part"
  mv "$run/eval30-final.json.part" "$run/eval30-final.json"
fi
if [[ -n ${BEST:-} && ! -f $run/eval30-best.json ]]; then
  "$bin/battle" eval "$run" --best --episodes 30 --seed 1000 --no-progress \
    --record "$run/record-eval30-best.json" --json > "$run/eval30-best.json.part"
  mv "$run/eval30-best.json.part" "$run/eval30-best.json"
fi
if [[ ! -f $run/eval100-final.json ]]; then
  "$bin/battle" eval "$run" --episodes 100 --seed 2000 --no-progress \
    --record "$run/record-eval100-final.json" --json > "$run/eval100-final.json.part"
  mv "$run/eval100-final.json.part" "$run/eval100-final.json"
fi
