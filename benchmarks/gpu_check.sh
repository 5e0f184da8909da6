#!/usr/bin/env bash
# One-shot check of the MuJoCo Warp backend on a GPU: parity with the C backend and throughput for every
# task, into one JSON file. Nothing here has been run on this project's machines (they have no GPU).
#
#   bash benchmarks/gpu_check.sh                  # cuda:0, writes gpu_check.json
#   bash benchmarks/gpu_check.sh cuda:1 out.json
#
# Needs the CUDA build of torch 2.13.0 and requirements.txt (mujoco-warp, warp-lang). Takes about 10-30 min, most
# of it kernel compilation on the first run (cached in ~/.cache/warp afterwards).
set -euo pipefail
cd "$(dirname "$0")/.."
DEVICE="${1:-cuda}"
OUT="${2:-gpu_check.json}"
TMP="$(mktemp -d)"
trap 'rm -rf "$TMP"' EXIT
python - "$DEVICE" > "$TMP/device.json" <<'PY'
import json, sys, torch, warp, importlib.metadata as md
device = torch.device(sys.argv[1])
if device.type != "cuda" or not torch.cuda.is_available():
    sys.exit(f"error: device {sys.argv[1]}: needs a CUDA device and torch's CUDA build")
warp.config.log_level = warp.LOG_WARNING  # no greeting on stdout, which is this JSON
warp.init()
print(json.dumps(dict(
    gpu=torch.cuda.get_device_name(device), torch=torch.__version__, torch_cuda=torch.version.cuda,
    warp=warp.config.version, mujoco_warp=md.version("mujoco-warp"), mujoco=md.version("mujoco"),
    driver=warp.get_cuda_driver_version(), conditional_graphs=warp.is_conditional_graph_supported(),
)))
PY
# parity: 64 worlds, the same figures tests/test_warp.py asserts on Warp's CPU device; humanoid overflow at 4096
python benchmarks/warp_parity.py --device "$DEVICE" --num-envs 64 --out "$TMP/parity.jsonl"
python benchmarks/warp_parity.py --device "$DEVICE" --tasks humanoid --num-envs 4096 --steps 10 \
  --overflow-steps 600 --out "$TMP/overflow.jsonl"
# throughput at the paper's 4096 envs: raw, env and training SPS (benchmarks/throughput.py's columns)
python benchmarks/throughput.py --all-tasks --sim warp --device "$DEVICE" --num-envs 4096 --steps 200 \
  --train-iterations 2 --repeats 1 --out "$TMP/throughput.jsonl"
python - "$TMP" "$OUT" <<'PY'
import json, os, sys
tmp, out = sys.argv[1:]
lines = lambda name: [json.loads(l) for l in open(os.path.join(tmp, name))]
result = dict(device=json.load(open(os.path.join(tmp, "device.json"))), parity=lines("parity.jsonl"),
              humanoid_overflow_4096=lines("overflow.jsonl"), throughput=lines("throughput.jsonl"))
with open(out + ".tmp", "w") as f:
    json.dump(result, f, indent=1)
os.replace(out + ".tmp", out)
print(f"wrote {out}")
PY
