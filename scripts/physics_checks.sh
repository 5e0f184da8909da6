#!/usr/bin/env bash
# do the physics choices decide results? Two checks, CPU preset, one simulator and one torch
# thread per run, two runs at a time (2-core machine):
#   speed limit   Table 2's Pendubot set (seed 42: beta 0 raw, beta 1 raw, beta 1 capped c = 4) with the hinge speed
#                 clamp at 200 rad/s instead of 20 (analysis/runaway_spin.py: 200 is above every RK4 speed of
#                 torque-limited pumping), then its one-iteration probes (Table 2 columns);
#   cart damping  Cartpole at beta 0, full and no-velocity observation, with slider damping: Isaac Lab's 10 N s/m
#                 (seeds 0-2; with our 10 N force bound the cart's terminal speed is 1 m/s), beside the
#                 undamped records of results/no-velocity/. Not run: 1 N s/m (Isaac Lab's damping-to-force ratio,
#                 10 N s/m against its 100 N action scale, at our bound) for seeds 0-2: uncomment the loop below.
#   bash scripts/physics_checks.sh
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p runs/logs
export OMP_NUM_THREADS=1
jobs=(
  "--task pendubot --seed 42 --beta 0 --speed-limit 200"
  "--task pendubot --seed 42 --beta 1 --speed-limit 200"
  "--task pendubot --seed 42 --beta 1 --velocity-cap 4 --speed-limit 200"
)
for seed in 0 1 2; do
  jobs+=("--task cartpole --seed $seed --cart-damping 10" "--task cartpole --seed $seed --cart-damping 10 --obs no-velocity")
done
# for seed in 0 1 2; do
#   jobs+=("--task cartpole --seed $seed --cart-damping 1" "--task cartpole --seed $seed --cart-damping 1 --obs no-velocity")
# done
printf '%s\n' "${jobs[@]}" | xargs -P 2 -I{} sh -c \
  'python ppo_stabilize.py {} --sim-threads 1 --torch-threads 1 --no-progress > "runs/logs/$(echo {} | tr " -" "__").txt" 2>&1'
python analysis/grid_tables.py collect --runs-dir runs results/cap --name-prefix pendubot_vmax200__ pendubot__ \
  --seeds 42 --any-cap --beta None --out results/physics/speed_limit
python probe_critic.py --runs runs/pendubot_vmax200__beta0__capnone__full__cpu__s42__9477c161 \
  runs/pendubot_vmax200__beta1__capnone__full__cpu__s42__74db8d17 runs/pendubot_vmax200__beta1__cap4__full__cpu__s42__e2f8b8d7 \
  --out-dir results/physics/speed_limit/probe
python analysis/grid_tables.py collect --runs-dir runs results/no-velocity --name-prefix cartpole__ cartpole_damp10__ \
  cartpole_damp1__ --seeds 0 1 2 --obs any --out results/physics/cart_damping
# how far each 200 rad/s run is from its 20 rad/s twin (results/cap/), per logged training column
python - <<'PY' | tee results/physics/speed_limit/twins.txt
import csv, glob
cols = ["mean_return", "value_loss", "mean_r0", "mean_e_v", "kl", "action_std"]
for new_run in sorted(glob.glob("results/physics/speed_limit/pendubot_vmax200__*")):
    old_run = glob.glob(new_run.replace("pendubot_vmax200__", "pendubot__").rsplit("__", 1)[0] + "__*")[0]
    new = list(csv.DictReader(open(f"{new_run}/metrics.csv")))
    old = list(csv.DictReader(open(f"{old_run}/curves.csv")))  # curves.csv rounds to 6 significant digits
    rel = [max(abs(float(a[c]) - float(b[c])) / max(abs(float(b[c])), 1e-9) for c in cols) for a, b in zip(new, old)]
    first = next((int(a["iteration"]) for a, r in zip(new, rel) if r > 1e-4), None)
    print(f"{new_run.split('/')[-1]} vs {old_run.split('/')[-1]}: {len(rel)} iterations, max relative difference "
          f"{max(rel):.1e}, first iteration differing by > 1e-4: {first}; training e_v at iterations 5 / 50 / 399: "
          + " / ".join(f"{float(new[i]['mean_e_v']):.2f} vs {float(old[i]['mean_e_v']):.2f}" for i in (5, 50, 399)))
PY
