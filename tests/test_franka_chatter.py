"""benchmarks/franka_chatter.py: the chatter metrics on synthetic joint speeds, and a smoke test on a checkpoint of
a tiny Franka training."""
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
import franka_chatter  # noqa: E402


def test_chatter_metrics_on_synthetic_speeds():
    T = 6
    alternating = np.array([(-1.0) ** t for t in range(T + 1)])  # period-2 chatter: a sign change every step
    drifting = np.full(T + 1, 0.5)  # one direction: no sign change
    half = np.array([1.0, -1.0, -1.0, 1.0, 1.0, -1.0, -1.0])  # flips at steps 1, 3, 5 of 6
    qvel = np.stack([alternating, drifting, half], axis=1)[:, None, :].repeat(2, axis=1)  # [T + 1, 2 envs, 3 joints]
    flips, speed = franka_chatter.chatter_metrics(qvel)
    np.testing.assert_allclose(flips, [1.0, 0.0, 0.5])
    np.testing.assert_allclose(speed, [1.0, 0.5, 1.0])
    still = np.zeros((T + 1, 2, 1))  # a joint at rest has no sign, so no flips
    np.testing.assert_allclose(franka_chatter.chatter_metrics(still)[0], [0.0])


def test_smoke_on_a_tiny_franka_checkpoint(tmp_path):
    tiny = ["--task", "franka", "--num-envs", "8", "--num-steps", "16", "--iterations", "1", "--checkpoint-interval",
            "1", "--eval-bank-size", "4", "--hidden", "8", "--no-progress", "--sim-threads", "1", "--torch-threads",
            "1", "--runs-dir", str(tmp_path / "runs"), "--run-name", "tiny"]
    out = subprocess.run([sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *tiny], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    ckpt = tmp_path / "runs" / "tiny" / "checkpoints" / "model_0.pt"
    result = tmp_path / "chatter.json"
    out = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "franka_chatter.py"), str(ckpt), "--out",
                          str(result)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    (record,) = json.loads(result.read_text())
    assert record["target"] == "full" and record["iteration"] == 0 and len(record["sign_flip_fraction_per_joint"]) == 7
    assert 0.0 <= record["P_pR_second_half"] <= 1.0 and 0.0 <= record["P_v_second_half"] <= 1.0
