#!/usr/bin/env bash
# The README's planar results: the four planar tasks at beta = 0, full observation, CPU preset, seeds 0 1 2.
# Two runs at a time with one simulator thread and one torch thread each (2-core machine), then the table.
#   bash scripts/run_planar_beta0.sh [tasks...]
# Kept because results/planar_beta0/ is its output. sweep.py supersedes it: the same runs (same runs/<name>/ folders,
# recorded into results/beta/) come from
#   python sweep.py beta --betas 0 --seeds 0 1 2 --tasks cartpole pendubot double_cartpole acrobot
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs
tasks=${*:-"cartpole pendubot double_cartpole acrobot"}
export OMP_NUM_THREADS=1
jobs=()
for task in $tasks; do
  for seed in 0 1 2; do
    jobs+=("--task $task --seed $seed")
  done
done
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c \
  'python ppo_stabilize.py {} --sim-threads 1 --torch-threads 1 --no-progress > "runs/log_$(echo {} | tr " -" "__").txt" 2>&1'
python analysis/grid_tables.py collect --runs-dir runs --out results/planar_beta0 --beta 0 --obs full --preset cpu
