"""analysis/franka_chatter.py: the chatter metrics on synthetic joint speeds, and a smoke test on a checkpoint of
a tiny Franka training."""

import json
import os
import subprocess
import sys

import numpy as np
import torch
from tiny import tiny_run_flags

import ppo_stabilize as ps
from analysis import franka_chatter

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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
    tiny = [
        "--task",
        "franka",
        *tiny_run_flags(iterations=1),
        "--runs-dir",
        str(tmp_path / "runs"),
        "--run-name",
        "tiny",
    ]
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *tiny], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    ckpt = tmp_path / "runs" / "tiny" / "checkpoints" / "model_0.pt"
    result = tmp_path / "chatter.json"
    out = subprocess.run(
        [sys.executable, os.path.join(ROOT, "analysis", "franka_chatter.py"), str(ckpt), "--out", str(result)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    (record,) = json.loads(result.read_text())
    assert record["target"] == "full" and record["iteration"] == 0 and record["window_steps"] == "300-599"
    # the same replay written here from the docstring: the deterministic policy on the bank, control steps 1..599
    # (no time-out yet), second half = the states after steps 300..599, flips against the state one step before
    state = torch.load(ckpt, weights_only=False)
    cfg = state["config"]
    task = ps.task_of(cfg)
    env = ps.StabilizeVecEnv(task, 4, cfg["obs"], cfg["beta"], cfg["velocity_cap"], sim_threads=1)
    agent = ps.Agent(28, 7, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])
    agent.load_state_dict(state["agent"])
    obs, _ = env.reset_to(*ps.start_bank(task, 4))
    qvel, p_pr, p_v = [env.physics_state().qvel.copy()], [None], [None]  # index = control step
    with torch.no_grad():
        for _ in range(599):
            obs, _, _, _, info = env.step(agent.policy_mean(torch.as_tensor(obs)).numpy())
            qvel.append(env.physics_state().qvel.copy())
            p_pr.append(info["success_parts"]["P_pR"])
            p_v.append(info["success_parts"]["P_v"])
    window = range(300, 600)
    flips = np.mean([np.sign(qvel[t]) * np.sign(qvel[t - 1]) < 0 for t in window], axis=(0, 1))
    speed = np.mean([np.abs(qvel[t]) for t in window], axis=(0, 1))
    assert record["sign_flip_fraction_per_joint"] == [round(float(x), 3) for x in flips]
    assert record["mean_abs_qdot_per_joint"] == [round(float(x), 3) for x in speed]
    assert record["P_pR_second_half"] == round(float(np.mean([p_pr[t] for t in window])), 3)
    assert record["P_v_second_half"] == round(float(np.mean([p_v[t] for t in window])), 3)
