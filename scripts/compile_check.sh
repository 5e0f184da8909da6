#!/bin/bash
# results/compile/: ppo_stabilize.py --compile True against the eager Fig. 2 runs, paired by seed (Cartpole and
# Pendubot at beta = 0, seeds 0-2, CPU preset, one thread each); then the RESULTS.md block that compares them.
# One sweep per seed list, so that two of them can share a machine: bash scripts/compile_check.sh 0 1 & ... 2
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=("${@:-0 1 2}")
python sweep.py beta --tasks cartpole pendubot --betas 0 --seeds ${seeds[*]} --compile True \
  --results-dir results/compile --threads-per-run 1 --jobs 1 --no-progress
python analysis/results_tables.py
