#!/usr/bin/env bash
# Issue 22's long runs (--preset cpu-long, beta = 0), two at a time (one per core), in priority order: a run saved
# in results/long/ is continued exactly (results/long.py continue), a missing one is started. Finished runs (budget
# or stopping rule) return at once. Logs: runs/logs/long_<task>_s<seed>.txt.
#
#   setsid bash results/long_runs.sh & echo $! > runs/long_runs.pgid
#   # before the session ends, best right after a checkpoint (every 10 iterations; a kill loses at most the 10 since):
#   kill -- -$(cat runs/long_runs.pgid); python results/long.py save && python results/long.py report  # commit results/long/
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs/logs
jobs=()
for spec in "acrobot 0" "double_cartpole 0" "acrobot 1" "double_cartpole 1" "acrobot 2" "double_cartpole 2"; do
  read -r task seed <<< "$spec"
  saved=$(ls -d results/long/${task}__beta0__capnone__full__cpu-long__s${seed}__* 2>/dev/null | head -n 1 || true)
  if [ -n "$saved" ]; then
    jobs+=("python results/long.py continue $(basename "$saved") --no-progress > runs/logs/long_${task}_s${seed}.txt 2>&1")
  else
    jobs+=("python ppo_stabilize.py --task $task --preset cpu-long --seed $seed --sim-threads 1 --torch-threads 1 \
--no-progress > runs/logs/long_${task}_s${seed}.txt 2>&1")
  fi
done
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c '{}'
