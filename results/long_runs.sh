#!/usr/bin/env bash
# Issue 22's long runs (--preset cpu-long), two at a time (one per core), in priority order: a run saved in
# results/long/ is continued exactly (results/long.py continue), a missing one is started. Finished runs (budget or
# stopping rule) return at once. Logs: runs/logs/long_<task>_s<seed>_beta<beta>_<obs>.txt.
# Each line of the queue: task seed beta obs iterations ("-": the preset's 3e8-step budget). The contrasts of
# Fig. 2 (beta 0.01) and Fig. 3 (no-velocity) run to the budget at which beta = 0 met the stopping rule in that seed
# (double cart seed 0: 1731 iterations, 1.33e8 steps), with the same stopping rule.
#
#   setsid bash results/long_runs.sh & echo $! > runs/long_runs.pgid
#   # before the session ends, best right after a checkpoint (every 10 iterations; a kill loses at most the 10 since):
#   kill -- -$(cat runs/long_runs.pgid); python results/long.py save && python results/long.py report  # commit results/long/
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs/logs
QUEUE=${QUEUE:-"acrobot 0 0 full -
double_cartpole 0 0 full -
acrobot 1 0 full -
double_cartpole 0 0.01 full 1731
double_cartpole 0 0 no-velocity 1731
double_cartpole 1 0 full -
acrobot 2 0 full -
double_cartpole 2 0 full -"}
jobs=()
while read -r task seed beta obs iterations; do
  log="runs/logs/long_${task}_s${seed}_beta${beta}_${obs}.txt"
  saved=$(ls -d results/long/${task}__beta${beta}__capnone__${obs}__cpu-long__s${seed}__* 2>/dev/null | head -n 1 || true)
  if [ -n "$saved" ]; then
    jobs+=("python results/long.py continue $(basename "$saved") --no-progress > $log 2>&1")
  else
    budget=""; [ "$iterations" != "-" ] && budget="--iterations $iterations"
    jobs+=("python ppo_stabilize.py --task $task --preset cpu-long --seed $seed --beta $beta --obs $obs $budget \
--sim-threads 1 --torch-threads 1 --no-progress > $log 2>&1")
  fi
done <<< "$QUEUE"
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c '{}'
