#!/usr/bin/env bash
# Does the flip reruns' change (two torch and MuJoCo threads where the release used one) touch only the last bits of
# the arithmetic? Each task's first ITERATIONS (default 10) iterations (beta = 0, seed 0, the CPU preset) with one
# thread and with two, compared column by column by `analysis/record_stays.py report --rtol 0`: the first iteration
# and column that differ and the largest relative difference there. About 30 core-minutes.
#   bash scripts/last_bits.sh                 # runs/last_bits/threads1/, threads2/ and table.md
#   TREE=/path/to/release bash scripts/last_bits.sh   # the runs made by the ppo_stabilize.py of another tree (e.g. a
#                                                     # `git archive` of the release commit, as the flip reruns)
#   TASKS=cartpole EXTRA="--num-envs 4 --num-steps 8 --eval-bank-size 2" RUNS=/tmp/lb bash scripts/last_bits.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
TASKS=${TASKS:-"acrobot pendubot cartpole double_cartpole quadcopter franka humanoid"}
RUNS=$(realpath -m "${RUNS:-runs/last_bits}")
TREE=${TREE:-.}
ITERATIONS=${ITERATIONS:-10}
for threads in 1 2; do
  for task in $TASKS; do
    # shellcheck disable=SC2086
    (cd "$TREE" && "$PYTHON" ppo_stabilize.py --task "$task" --beta 0 --seed 0 --iterations "$ITERATIONS" ${EXTRA:-} \
      --no-progress --runs-dir "$RUNS/threads$threads" --sim-threads "$threads" --torch-threads "$threads" >/dev/null)
  done
done
"$PYTHON" analysis/record_stays.py report --records "$RUNS"/threads1/*/ --reruns "$RUNS/threads2" --rtol 0 \
  --out "$RUNS/table.md"
