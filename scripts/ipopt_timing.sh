#!/usr/bin/env bash
# IPOPT: where one slow solve's time goes (IPOPT's own timing statistics), for the two cases that miss the
# goal (pendubot beta 1, acrobot beta 0), start 0 from the hold guess, jit, the protocol's options otherwise; then
# pendubot beta 1 with SPRAL, the other sparse linear solver in casadi's IPOPT build (HSL's are not shipped).
# Run on an idle machine (one core is used):  bash scripts/ipopt_timing.sh > results/speed/round3/ipopt_timing.txt
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_CANCELLATION=TRUE OMP_PROC_BIND=TRUE OMP_NUM_THREADS=1  # SPRAL needs the first two; one thread for both solvers
for case in "pendubot 1 mumps" "acrobot 0 mumps" "pendubot 1 spral"; do
  read -r task beta solver <<< "$case"
  echo "## $task, beta $beta, start 0, linear solver $solver"
  python benchmarks/ipopt_solve_time.py --tasks "$task" --betas "$beta" --starts 0 --jit-only \
    --ipopt-option print_timing_statistics=yes print_level=5 linear_solver="$solver" 2>&1 |
    grep -E '^(OverallAlgorithm| UpdateHessian| ComputeSearchDirection| CheckConvergence|PDSystemSolverTotal| LinearSystemBackSolve|Function Evaluations| Objective function| Equality constraint| Lagrangian Hessian|Number of Iterations|\{)' || true
done
