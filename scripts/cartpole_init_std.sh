#!/usr/bin/env bash
# Cartpole seed 3 (it never leaves the bottom at any beta): does a larger initial action std avoid such a
# start? Held-out seeds 100-109 only (never the reported 0 1 2 3 42), full CPU-preset runs at beta = 0 with
# --init-std 0.7 (the preset's value) and 1.0, two at a time (one core each); each std in a runs folder of its own,
# then one `analysis/grid_tables.py collect` table per std (results/cartpole_init_std/std<value>/table.md). About
# 90 min on 2 cores.
#   bash scripts/cartpole_init_std.sh
#   SEEDS="100 101" EXTRA="--iterations 2 --num-steps 16" RUNS=/tmp/r OUT=/tmp/o bash scripts/cartpole_init_std.sh
#   COLLECT_ONLY=1 bash scripts/cartpole_init_std.sh     # the tables again from the runs already in $RUNS
# Besides the tables, $OUT/per_seed.md: each seed's best evaluation under each std (from the runs' summary.json).
set -euo pipefail
cd "$(dirname "$0")/.."
SEEDS=${SEEDS:-"100 101 102 103 104 105 106 107 108 109"}
STDS=${STDS:-"0.7 1.0"}
RUNS=${RUNS:-runs/cartpole_init_std}
OUT=${OUT:-results/cartpole_init_std}
export EXTRA=${EXTRA:-} RUNS OMP_NUM_THREADS=1
if [ -z "${COLLECT_ONLY:-}" ]; then
  for std in $STDS; do mkdir -p "$RUNS/std$std"; done
  for std in $STDS; do for seed in $SEEDS; do echo "$std $seed"; done; done | xargs -P 2 -L 1 sh -c \
    'python ppo_stabilize.py --task cartpole --seed "$1" --init-std "$0" $EXTRA --runs-dir "$RUNS/std$0" \
       --sim-threads 1 --torch-threads 1 --no-progress > "$RUNS/std$0/log_s$1.txt" 2>&1'
fi
for std in $STDS; do
  # shellcheck disable=SC2086
  python analysis/grid_tables.py collect --runs-dir "$RUNS/std$std" --out "$OUT/std$std" --seeds $SEEDS
done
STDS="$STDS" SEEDS="$SEEDS" python - > "$OUT/per_seed.md" <<'PY'
import glob, json, os
stds, seeds, runs = os.environ["STDS"].split(), os.environ["SEEDS"].split(), os.environ["RUNS"]
print("| seed | " + " | ".join(f"init std {s}: best success / dwell (s), at iteration" for s in stds) + " |")
print("|---" * (len(stds) + 1) + "|")
for seed in seeds:
    cells = []
    for std in stds:
        found = glob.glob(os.path.join(runs, f"std{std}", f"cartpole__*__s{seed}__*", "summary.json"))
        best = json.load(open(found[0]))["best"] if found else None
        cells.append(f"{best['success_rate']:.3f} / {best['dwell']:.2f}, {best['iteration']}" if best else "not run")
    print(f"| {seed} | " + " | ".join(cells) + " |")
PY
