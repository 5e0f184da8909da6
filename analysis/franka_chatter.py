"""The Franka late chatter (RESULTS.md section 1): how much the joints of a trained policy oscillate at the target.

  python analysis/franka_chatter.py runs/<franka run>/checkpoints/model_299.pt [--out results/franka_chatter.json]

Replays the deterministic policy of one checkpoint on the selection bank (128 starts, 600 steps at 30 Hz, as
ppo_stabilize.evaluate) and, over the second half of the episode, reports per joint the fraction of steps whose
joint speed changes sign from the previous step (a period-2 chatter gives ~1, a settled or smoothly moving joint
~0), the mean |qdot|, and the occupancies of the success parts P_pR (hand on the pose) and P_v (||qdot|| < 0.25).
"""

import argparse
import json

import numpy as np
import torch

import ppo_stabilize as ps


def chatter_metrics(qvel: np.ndarray):
    """qvel [T + 1, N, nq] -> per joint (fraction of the T steps whose speed has the opposite sign of the previous
    step's, mean |qdot| over the last T steps)."""
    flips = (np.sign(qvel[1:]) * np.sign(qvel[:-1]) < 0).mean(axis=(0, 1))
    return flips, np.abs(qvel[1:]).mean(axis=(0, 1))


@torch.no_grad()
def chatter(ckpt_path: str) -> dict:
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    cfg = ckpt["config"]
    if cfg["task"] != "franka":
        raise SystemExit(f"{ckpt_path}: checkpoint of task {cfg['task']!r}; this diagnostic is for task 'franka'")
    task = ps.task_of(cfg)
    bank = ps.start_bank(task, cfg["eval_bank_size"])
    env = ps.env_for(cfg, len(bank[0]), sim_threads=1)
    agent = ps.agent_from_checkpoint(torch.load(ckpt_path, map_location="cpu", weights_only=False), cfg)
    obs, _ = env.reset_to(*bank)
    qvel, p_pr, p_v = [], [], []
    for _ in range(task.episode_steps - 1):  # no resets: Franka has no termination; the time-out is step 600
        action = agent.policy_mean(torch.as_tensor(obs))
        if cfg["action_clip"] is not None:
            action = action.clamp(-cfg["action_clip"], cfg["action_clip"])
        obs, _, _, truncated, info = env.step(action.numpy())
        assert not truncated.any(), "a trajectory was reset before the time-out"
        qvel.append(env.physics_state().qvel.copy())
        p_pr.append(info["success_parts"]["P_pR"])
        p_v.append(info["success_parts"]["P_v"])
    env.close()
    half = task.episode_steps // 2
    # after control steps half-1 .. T-1: one row before the window for its first flip
    flips, speed = chatter_metrics(np.stack(qvel)[half - 2 :])
    return {
        "checkpoint": ckpt_path,
        "target": cfg["franka_target"],
        "beta": cfg["beta"],
        "seed": cfg["seed"],
        "iteration": int(ckpt["iteration"]),
        "window_steps": f"{half}-{task.episode_steps - 1}",
        "sign_flip_fraction_per_joint": [round(float(x), 3) for x in flips],
        "mean_abs_qdot_per_joint": [round(float(x), 3) for x in speed],
        "P_pR_second_half": round(float(np.stack(p_pr)[half - 1 :].mean()), 3),
        "P_v_second_half": round(float(np.stack(p_v)[half - 1 :].mean()), 3),
    }


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoints", nargs="+", help="model_<it>.pt files of Franka runs")
    parser.add_argument("--out", default=None, help="write the results as a JSON list to this file")
    args = parser.parse_args()
    torch.set_num_threads(1)
    results = [chatter(path) for path in args.checkpoints]
    for r in results:
        print(json.dumps(r))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)
