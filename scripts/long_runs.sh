#!/usr/bin/env bash
# The long runs (--preset cpu-long), two at a time (one per core), in priority order: a run saved in
# results/long/ is continued exactly (analysis/long_runs.py continue), a missing one is started. Finished runs
# (budget or stopping rule) return at once; a run finished and recorded by sweep.py in another results/ folder is
# skipped.
# Logs: runs/logs/long_<task>_s<seed>_beta<beta>_cap<cap>_<obs>.txt.
# Each line of the queue: task seed beta obs cap iterations [preset] (cap "none": raw e_v; iterations "-": the
# preset's budget, cpu-long's 3e8 steps; preset: cpu-long unless given). The contrasts of Fig. 2 (beta 0.01) and
# Fig. 3 (no-velocity) run to the budget at which beta = 0 met the stopping rule in that seed (double cart seed 0: 1731
# iterations, 1.33e8 steps; seed 1: 2091, 1.61e8; seed 2: 1391, 1.07e8), with the same stopping rule. Fig. 4's repair
# (pendubot, beta 1, raw and capped at c = 4) runs 1200 iterations (9.2e7 steps, 3x the CPU preset, within whose 400
# iterations the beta = 0 runs reach best dwell 5.52 +- 2.88 s: results/beta/table.md). Humanoid's no-velocity
# ablation (seed 0) runs at the CPU preset, the budget of its beta = 0 run in results/beta/. Last, the double cart at
# beta = 0 on the paper's other two seeds (3 and 42), the task that reproduces in seeds 0-2.
#
#   setsid bash scripts/long_runs.sh & echo $! > runs/long_runs.pgid
#   # before the machine goes, best right after a checkpoint (every 10 iterations; a kill loses at most the 10 since):
#   kill -- -$(cat runs/long_runs.pgid)
#   python analysis/long_runs.py save && python analysis/long_runs.py report  # then commit results/long/
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs/logs
QUEUE=${QUEUE:-"acrobot 0 0 full none -
double_cartpole 0 0 full none -
acrobot 1 0 full none -
double_cartpole 0 0.01 full none 1731
humanoid 0 0 no-velocity none - cpu
double_cartpole 0 0 no-velocity none 1731
double_cartpole 1 0 full none -
acrobot 2 0 full none -
double_cartpole 2 0 full none -
double_cartpole 1 0.01 full none 2091
double_cartpole 1 0 no-velocity none 2091
double_cartpole 2 0.01 full none 1391
double_cartpole 2 0 no-velocity none 1391
pendubot 0 1 full none 1200
pendubot 0 1 full 4 1200
pendubot 1 1 full none 1200
pendubot 1 1 full 4 1200
pendubot 2 1 full none 1200
pendubot 2 1 full 4 1200
double_cartpole 3 0 full none -
double_cartpole 42 0 full none -"}
jobs=()
while read -r task seed beta obs cap iterations preset; do
  preset=${preset:-cpu-long}
  log="runs/logs/long_${task}_s${seed}_beta${beta}_cap${cap}_${obs}.txt"
  run="${task}__beta${beta}__cap${cap}__${obs}__${preset}__s${seed}__*"
  saved=$(ls -d results/long/$run 2>/dev/null | head -n 1 || true)
  recorded=$(ls results/*/$run/summary.json 2>/dev/null | grep -v '^results/long/' | head -n 1 || true)
  if [ -z "$saved" ] && [ -n "$recorded" ]; then  # finished and recorded by sweep.py (e.g. results/no-velocity/)
    echo "$task seed $seed beta $beta $obs cap $cap $preset: recorded in $(dirname "$recorded")"
  elif [ -n "$saved" ]; then
    jobs+=("python analysis/long_runs.py continue $(basename "$saved") --no-progress > $log 2>&1")
  else
    budget=""; [ "$iterations" != "-" ] && budget="--iterations $iterations"
    [ "$cap" != "none" ] && budget="$budget --velocity-cap $cap"
    jobs+=("python ppo_stabilize.py --task $task --preset $preset --seed $seed --beta $beta --obs $obs $budget \
--sim-threads 1 --torch-threads 1 --no-progress > $log 2>&1")
  fi
done <<< "$QUEUE"
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c '{}'
