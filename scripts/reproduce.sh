#!/usr/bin/env bash
# Every CPU-preset record behind Figs. 2, 3, 4 and 6 of README and RESULTS, as one resumable queue of sweep.py
# grids in the release's order: every task's beta = 0 (Fig. 2), then Fig. 3 (no velocity), Fig. 4 (the cap),
# Fig. 6 (Full vs Partial), then beta > 0 (Fig. 2). The paper's five seeds {0, 1, 2, 3, 42}, the humanoid's 0-2.
# Running it again continues what is left: sweep.py skips recorded points and resumes interrupted runs.
#   bash scripts/reproduce.sh --dry-run                       # every run, which are recorded, the core-hours left
#   bash scripts/reproduce.sh --results-dir runs/release      # records into runs/release/<experiment>/ (default:
#                                                             # runs/records); one core per run, two at a time here
# A release replaces the committed records whole: run it into an empty --results-dir from a `git archive` of the
# release commit, then move each figure's records into results/ together (never mixed with older ones).
# Any further flag goes to every sweep.py call (e.g. --jobs 1, --threads-per-run 1).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
OTHERS=(acrobot pendubot cartpole double_cartpole quadcopter franka)
PENALTIES=(0.01 0.1 1 10)

grid() { # grid EXPERIMENT FLAGS...: the non-humanoid tasks with five seeds, then the humanoid with three
  local experiment="$1" tasks=()
  shift
  case "$experiment" in
  cap) tasks=(pendubot franka) ;;
  completeness) tasks=(franka) ;;
  *) tasks=("${OTHERS[@]}") ;;
  esac
  "$PYTHON" sweep.py "$experiment" --tasks "${tasks[@]}" --seeds 0 1 2 3 42 "${@}"
  if [ "$experiment" = beta ] || [ "$experiment" = no-velocity ]; then
    "$PYTHON" sweep.py "$experiment" --tasks humanoid --seeds 0 1 2 "${@}"
  fi
}

grid beta --betas 0 "$@"
grid no-velocity "$@"
grid cap "$@"
grid completeness "$@"
grid beta --betas "${PENALTIES[@]}" "$@"
