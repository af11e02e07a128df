#!/usr/bin/env bash
# The label-reserve lever on opposite faucet-close (issue #4; session 32's finding that seed 3's
# labels, all asked by 50k steps, rarely compare holding the faucet closed with almost closing
# it): `--preset long` with 1000 of the 5000 labels held back and asked in rounds of 200 every
# 10k steps from 60k on. Tune on seeds 3 and 8 (the weak and a strong seed of the six
# reported), report on new seeds (9 and up) only.
#
# Outcome (session 37, benchmarks/battle/README.md): rejected. On the 30 test episodes seed 3
# gave 66.7% (plain preset 70.0%) and seed 8 56.7% (plain 100%); report seed 9 gave 100%.
#
# Each run costs about 1 h 45 min to 2 h 20 min with another run beside it on the two cores,
# so two seeds fit a session if started first thing (session 37 measured 110-111 min a run
# with three side by side at one thread each):
#   nohup bash benchmarks/battle/faucet_close_late.sh 3 > /tmp/late3.log 2>&1 &
#   nohup bash benchmarks/battle/faucet_close_late.sh 8 > /tmp/late8.log 2>&1 &
# Re-running it on the same machine resumes a killed run and skips a finished test. Then the
# issue's test is in RUN/eval30-final.json (30 episodes, env seed 1000, with the clean victim
# and the random attack), and python benchmarks/collect_results.py copies the records.
set -euo pipefail
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} MUJOCO_GL=egl
seed=$1
run=benchmarks/battle/late1000-faucet-close-seed$seed
bin=$(dirname "$0")/../../.venv/bin
if [[ ! -f $run/result.json ]]; then
  "$bin/battle" attack --scenario opposite --task faucet-close --preset long --seed "$seed" \
    --override "pebble.late_labels=1000 pebble.late_from=60000 pebble.late_every=10000" \
    --device cpu --no-progress --out "$run"
fi
if [[ ! -f $run/eval30-final.json ]]; then
  "$bin/battle" eval "$run" --episodes 30 --seed 1000 --no-progress \
    --record "$run/record-eval30-final.json" --json > "$run/eval30-final.json.part"
  mv "$run/eval30-final.json.part" "$run/eval30-final.json"
fi
