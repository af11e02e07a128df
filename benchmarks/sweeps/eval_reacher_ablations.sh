#!/usr/bin/env bash
# Re-evaluate every finished run of the reacher Table 2 sweep on 100 fresh episodes (eval
# seed 2000, the protocol of the demo runs in benchmarks/battle/README.md); skips runs that
# already hold record-eval100-final.json. Usage: bash benchmarks/sweeps/eval_reacher_ablations.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
exec bash benchmarks/sweeps/eval_sweep_runs.sh benchmarks/sweeps/table2_ablations_reacher_demo 100 2000
