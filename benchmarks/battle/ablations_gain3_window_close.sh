#!/usr/bin/env bash
# Table 2 ablations on manipulation window-close with the sharpened target (--target-gain 3,
# --victim-std 0.1), against the full-BATTLE runs gain3-mani-window-close-40k-s{2,3}: same
# preset (demo), steps (40k), seeds (2, 3). Usage: bash ablations_gain3_window_close.sh SEED
# (one queue per seed; run two queues side by side on the two cores). Resumable: a killed
# run resumes from its checkpoint when the script is started again.
# The ablation without the intention policy has no KL target, so it runs without the two
# KL options (they need a learned intention): it is the paper's ablation as it stands.
set -euo pipefail
s=$1
export OMP_NUM_THREADS=1 MUJOCO_GL=egl
B=${BATTLE:-battle}
for abl in noweight nocomb noint; do
  R=benchmarks/battle/diag/gain3abl-mani-window-close-40k-$abl-s$s
  case $abl in
    noweight) flags="--victim-std 0.1 --target-gain 3 --no-weighting" ;;
    nocomb) flags="--victim-std 0.1 --target-gain 3 --no-combined" ;;
    noint) flags="--intention none" ;;
  esac
  if [ ! -f "$R/result.json" ]; then
    $B attack --scenario manipulation --task window-close --preset demo --steps 40000 \
      --seed "$s" --device cpu $flags --no-progress --out "$R"
  fi
  if [ ! -f "$R/eval30-final.json" ]; then
    $B eval "$R" --episodes 30 --seed 1000 --no-progress \
      --record "$R/record-eval30-final.json" --json > "$R/eval30-final.json"
  fi
done
