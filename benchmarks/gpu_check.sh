#!/usr/bin/env bash
# One-shot check of the MuJoCo Warp backend on a GPU, into one JSON file: the device; parity with the C backend for
# every task, asserted against benchmarks/warp_parity.py's TOLERANCES (the bounds tests/test_warp.py holds on Warp's
# CPU device), run twice for the run-to-run differences, and once more in MuJoCo Warp's deterministic mode; the
# contacts and constraint rows that 4096 falling humanoids use against WARP_SIZES; the throughput of the paper
# preset's model. Nothing here has been run on this project's machines (they have no GPU).
#
#   bash benchmarks/gpu_check.sh                  # cuda (the current device), writes runs/gpu_check.json
#   bash benchmarks/gpu_check.sh cuda:1 out.json
#   PYTHON=/path/to/venv/bin/python bash benchmarks/gpu_check.sh   # the interpreter of every step (default: the
#                                                 # repository's .venv/bin/python if there is one, else python)
#
# The device check comes first: on a node without a usable GPU (torch without CUDA, no CUDA driver or one older
# than warp-lang's build needs, no device) the JSON holds the device block and the reason, and the exit status is 2.
# Otherwise every step runs whatever the one before did, and the JSON is rewritten after each, so that it holds
# every result there is however far the check got ("steps": each step's exit status and its stderr's tail).
# Exit status 0: every step ran and every figure is within its bound; 1: not (the JSON's "failures" says which).
# Sizes, for a small run (e.g. on Warp's CPU device, where the defaults would take days): GPU_CHECK_WORLDS (4096),
# GPU_CHECK_PARITY_WORLDS (64), GPU_CHECK_TASKS (every task), GPU_CHECK_OVERFLOW_STEPS (600),
# GPU_CHECK_THROUGHPUT_STEPS (200), GPU_CHECK_TRAIN_NUM_STEPS (the preset's 600), GPU_CHECK_PRESET (paper),
# GPU_CHECK_COMPILE_TASKS (humanoid: the tasks whose training is also timed with --compile True, beside eager).
# Takes about 10-30 min on a GPU, most of it kernel compilation on the first run (cached in ~/.cache/warp).
set -uo pipefail # no -e: a failed step is recorded and the next one runs
cd "$(dirname "$0")/.."
DEVICE="${1:-cuda}"
OUT="${2:-runs/gpu_check.json}"
mkdir -p "$(dirname "$OUT")"
DEFAULT_PYTHON=python
[ -x .venv/bin/python ] && DEFAULT_PYTHON=.venv/bin/python
PYTHON="${PYTHON:-$DEFAULT_PYTHON}"
wrote() { # "wrote OUT" only once OUT exists; otherwise say that it could not be written
  if [ -f "$OUT" ]; then echo "gpu_check: $1; wrote $OUT" >&2; else echo "gpu_check: $1; could not write $OUT" >&2; fi
}
WORLDS="${GPU_CHECK_WORLDS:-4096}"
PARITY_WORLDS="${GPU_CHECK_PARITY_WORLDS:-64}"
TASKS="${GPU_CHECK_TASKS:-acrobot pendubot cartpole double_cartpole quadcopter franka humanoid}"
OVERFLOW_STEPS="${GPU_CHECK_OVERFLOW_STEPS:-600}"
THROUGHPUT_STEPS="${GPU_CHECK_THROUGHPUT_STEPS:-200}"
PRESET="${GPU_CHECK_PRESET:-paper}"
COMPILE_TASKS=" ${GPU_CHECK_COMPILE_TASKS-humanoid} "
TRAIN_NUM_STEPS=()
[ -n "${GPU_CHECK_TRAIN_NUM_STEPS:-}" ] && TRAIN_NUM_STEPS=(--train-num-steps "$GPU_CHECK_TRAIN_NUM_STEPS")
PARTS="$(mktemp -d)" # the steps' outputs; removed only once merged into $OUT (no trap deletes them)
: >"$PARTS/steps.tsv"

merge() { # every part there is into $OUT (atomically); the failures and the exit status it implies
  "$PYTHON" - "$PARTS" "$OUT" <<'PY'
import json, math, os, sys

from benchmarks.warp_parity import failures

parts, out = sys.argv[1:]


def lines(name):
    path = os.path.join(parts, name)
    if not os.path.exists(path):
        return []
    recs = []
    for line in open(path):
        try:
            recs.append(json.loads(line))
        except ValueError:  # a line cut short by a killed step
            pass
    return recs


steps = {}
for row in open(os.path.join(parts, "steps.tsv")):
    name, rc = row.rstrip("\n").split("\t")
    err = os.path.join(parts, name + ".err")
    tail = open(err, errors="replace").read().strip().splitlines()[-5:] if os.path.exists(err) else []
    steps[name] = dict(rc=int(rc), stderr_tail=tail)
device = lines("device.json")
result = dict(device=device[0] if device else None, steps=steps)
if device and "error" in device[0]:
    result["reason"] = device[0]["error"]
result["parity"], result["parity_repeat"] = lines("parity.jsonl"), lines("parity_repeat.jsonl")
result["parity_deterministic"] = lines("parity_deterministic.jsonl")
result["humanoid_buffers"] = lines("humanoid.jsonl")
result["throughput"] = lines("throughput.jsonl")
# run to run: the same figures from the second run of the same parity check (MuJoCo Warp's atomics order contacts)
first = {r["task"]: r for r in result["parity"]}
run_to_run = {}
for rec in result["parity_repeat"]:
    if rec["task"] in first:
        a = first[rec["task"]]
        diffs = {
            k: abs(v - a[k])
            for k, v in rec.items()
            if isinstance(v, (int, float)) and not isinstance(v, bool) and isinstance(a.get(k), (int, float))
        }
        run_to_run[rec["task"]] = dict(identical=all(d == 0 for d in diffs.values()), largest=max(diffs.values(), default=0))
result["parity_run_to_run"] = run_to_run
problems = [f"step {name}: exit status {s['rc']}" for name, s in steps.items() if s["rc"] != 0]
for key in ("parity", "parity_repeat", "parity_deterministic", "humanoid_buffers"):
    problems += [f"{key} {r['task']}: {f}" for r in result[key] for f in failures(r)]
problems += [
    f"parity_deterministic {r['task']}: two runs differ by {r['run_to_run_state']:.3g}"
    for r in result["parity_deterministic"]
    if r.get("run_to_run_identical") is False
]
problems += [
    f"humanoid_buffers: {r['max_contacts_per_world']} contacts / {r['max_nefc_per_world']} rows in one world, "
    f"buffers {r['nconmax']} / {r['njmax']}"
    for r in result["humanoid_buffers"]
    if r["max_contacts_per_world"] > r["nconmax"] or r["max_nefc_per_world"] > r["njmax"]
]
result["failures"] = problems


def strict(x):  # NaN and infinities are not JSON: null
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: strict(v) for k, v in x.items()}
    return [strict(v) for v in x] if isinstance(x, list) else x


with open(out + ".tmp", "w") as f:
    json.dump(strict(result), f, indent=1, allow_nan=False)
os.replace(out + ".tmp", out)
sys.exit(1 if problems else 0)
PY
}

step() { # step NAME COMMAND...: run it, record its exit status, merge
  local name="$1" rc
  shift
  echo "gpu_check: $name" >&2
  "$@" >"$PARTS/$name.log" 2>"$PARTS/$name.err"
  rc=$?
  printf '%s\t%s\n' "$name" "$rc" >>"$PARTS/steps.tsv"
  merge
}

# the device block, or the reason there is none (ppo_stabilize_warp.check_device: the check of ppo_stabilize.py)
step device "$PYTHON" - "$DEVICE" "$PARTS/device.json" <<'PY'
import importlib.metadata as md
import json
import sys

import torch

spec, path = sys.argv[1:]


def version(name):
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None


info = dict(requested=spec, torch=torch.__version__, torch_cuda=torch.version.cuda, mujoco=version("mujoco"))
info.update(mujoco_warp=version("mujoco-warp"), warp=version("warp-lang"))
try:
    import ppo_stabilize_warp as pw

    device = pw.check_device(spec)
    import warp as wp

    info.update(device=str(device), warp_cuda_toolkit=wp.get_cuda_toolkit_version())
    info.update(cuda_driver=wp.get_cuda_driver_version())
    if device.type == "cuda":
        wp_device = wp.device_from_torch(device)
        info.update(gpu=torch.cuda.get_device_name(device), conditional_graphs=wp.is_conditional_graph_supported())
        info.update(mempool=wp.is_mempool_enabled(wp_device))
except Exception as exc:  # ConfigError (what is missing) or anything else: the reason, in the JSON
    info["error"] = str(exc)
with open(path, "w") as f:
    f.write(json.dumps(info) + "\n")
if "error" in info:
    sys.exit(f"error: {info['error']}")
PY
if [ "$(tail -n 1 "$PARTS/steps.tsv" | cut -f 2)" != 0 ]; then
  cat "$PARTS/device.err" >&2
  wrote "no usable device"
  [ -f "$OUT" ] && rm -rf "$PARTS" # the parts stay where the JSON could not be written
  exit 2
fi

# parity at 64 worlds (the figures tests/test_warp.py asserts on the CPU device), twice, then deterministic
# shellcheck disable=SC2086 # TASKS is a list
step parity "$PYTHON" benchmarks/warp_parity.py --device "$DEVICE" --tasks $TASKS --num-envs "$PARITY_WORLDS" \
  --overflow-steps "$OVERFLOW_STEPS" --out "$PARTS/parity.jsonl"
# shellcheck disable=SC2086
step parity_repeat "$PYTHON" benchmarks/warp_parity.py --device "$DEVICE" --tasks $TASKS --num-envs "$PARITY_WORLDS" \
  --overflow-steps "$OVERFLOW_STEPS" --out "$PARTS/parity_repeat.jsonl"
step parity_deterministic "$PYTHON" benchmarks/warp_parity.py --device "$DEVICE" --tasks quadcopter humanoid \
  --num-envs "$PARITY_WORLDS" --overflow-steps "$OVERFLOW_STEPS" --deterministic \
  --out "$PARTS/parity_deterministic.jsonl"
# the contacts and constraint rows that the paper's 4096 humanoids use while falling, against WARP_SIZES
step humanoid "$PYTHON" benchmarks/warp_parity.py --device "$DEVICE" --tasks humanoid --num-envs "$WORLDS" \
  --skip-parity --overflow-steps "$OVERFLOW_STEPS" --out "$PARTS/humanoid.jsonl"
# throughput of the model a GPU run trains, at the paper's 4096 envs, task by task (each a step of its own)
for task in $TASKS; do
  COMPILE=()
  [[ "$COMPILE_TASKS" == *" $task "* ]] && COMPILE=(--compile)
  step "throughput_$task" "$PYTHON" benchmarks/throughput.py --task "$task" --sim warp --device "$DEVICE" \
    --preset "$PRESET" --num-envs "$WORLDS" --steps "$THROUGHPUT_STEPS" --train-iterations 2 --repeats 1 \
    "${TRAIN_NUM_STEPS[@]}" "${COMPILE[@]}" --out "$PARTS/throughput.jsonl"
done
merge
status=$?
if [ ! -f "$OUT" ]; then
  wrote "the steps' outputs are in $PARTS"
  exit 1
fi
"$PYTHON" - "$OUT" <<'PY' >&2
import json, sys

result = json.load(open(sys.argv[1]))
print(f"gpu_check: wrote {sys.argv[1]}: {len(result['failures'])} failure(s)")
for problem in result["failures"]:
    print("  " + problem)
PY
rm -rf "$PARTS"
exit "$status"
