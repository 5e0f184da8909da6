"""Speed changes must not change numbers (issue 19): tiny training runs, same seed and thread count, must log the same
metrics.csv and eval.jsonl as the code before the speed work, column by column except the timing columns, and end
with bit-identical network weights.

The fixture tests/fixtures/identical_metrics.json was written by the ORIGINAL code (the branch point of speed-19,
commit 64a6d99) with

    python tests/test_identical_metrics.py --write

Rewrite it only for a change that is meant to alter the numbers, never for a speed change.
"""
import csv
import hashlib
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURE = os.path.join(ROOT, "tests", "fixtures", "identical_metrics.json")
TIMING = {"wall_s", "sps"}  # metrics.csv / eval.jsonl columns that measure time, not learning
RUNS = {
    # the run: cartpole, default eval bank
    "cartpole": ["--task", "cartpole", "--num-envs", "4", "--num-steps", "16", "--iterations", "3",
                 "--checkpoint-interval", "1"],
    # a goal task (quadcopter) and one with action clipping, terminations and the fall reward (humanoid)
    "quadcopter": ["--task", "quadcopter", "--num-envs", "4", "--num-steps", "16", "--iterations", "2",
                   "--checkpoint-interval", "1", "--eval-bank-size", "4"],
    "humanoid": ["--task", "humanoid", "--num-envs", "4", "--num-steps", "16", "--iterations", "2",
                 "--checkpoint-interval", "1", "--eval-bank-size", "4", "--beta", "0.5", "--velocity-cap", "2"],
}
COMMON = ["--sim-threads", "1", "--torch-threads", "1", "--no-progress", "--seed", "3"]


def tiny_run(name, runs_dir):
    """Train RUNS[name] in a fresh process; returns its logs without timing columns and a hash of the final weights."""
    run_dir = os.path.join(runs_dir, name)
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *RUNS[name], *COMMON,
                           "--runs-dir", runs_dir, "--run-name", name], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        metrics = [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(f)]
    with open(os.path.join(run_dir, "eval.jsonl")) as f:
        evals = [{k: v for k, v in json.loads(line).items() if k not in TIMING} for line in f]
    import torch
    last = max(int(f[6:-3]) for f in os.listdir(os.path.join(run_dir, "checkpoints")) if f.startswith("model_"))
    ckpt = torch.load(os.path.join(run_dir, "checkpoints", f"model_{last}.pt"), map_location="cpu",
                      weights_only=False)
    digest = hashlib.sha256()
    for key, tensor in sorted(ckpt["agent"].items()):
        digest.update(key.encode() + tensor.numpy().tobytes())
    return dict(metrics=metrics, eval=json.loads(json.dumps(evals)), weights_sha256=digest.hexdigest())


@pytest.mark.parametrize("name", list(RUNS))
def test_same_numbers_as_before_the_speed_work(name, tmp_path):
    with open(FIXTURE) as f:
        expected = json.load(f)[name]
    got = tiny_run(name, str(tmp_path))
    assert len(got["metrics"]) == len(expected["metrics"])
    for row_got, row_expected in zip(got["metrics"], expected["metrics"]):
        for column, value in row_expected.items():  # csv strings: exact repr, so equal strings = equal floats
            assert row_got[column] == value, (name, row_expected["iteration"], column)
    assert got["eval"] == expected["eval"]
    assert got["weights_sha256"] == expected["weights_sha256"]


if __name__ == "__main__":
    import tempfile
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_identical_metrics.py --write   (with the code the fixture must match)")
    with tempfile.TemporaryDirectory() as tmp:
        fixture = {name: tiny_run(name, tmp) for name in RUNS}
    os.makedirs(os.path.dirname(FIXTURE), exist_ok=True)
    with open(FIXTURE, "w") as f:
        json.dump(fixture, f, indent=1, sort_keys=True)
        f.write("\n")
    print(f"wrote {FIXTURE}")
