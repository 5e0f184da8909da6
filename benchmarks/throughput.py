"""Throughput of one task, same model and thread count throughout (a benchmark that prints figures, not a test).

  python benchmarks/throughput.py --task cartpole --num-envs 128

Prints, in control steps per second (one control step = the task's physics substeps):
  raw_long   mujoco.rollout physics alone, zero control, one call of many steps (upper bound: no call overhead)
  raw_step   mujoco.rollout physics alone, zero control, one call per control step (what an RL loop must do)
  env        StabilizeVecEnv.step with zero actions: physics + observations, rewards, success, resets
  train      end-to-end PPO SPS of ppo_stabilize.py (rollout with the policy + GAE + update), a few iterations
and the ratios env/raw_step, env/raw_long and train/env. A JSON line with every figure is printed last.
"""
import contextlib
import csv
import io
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Optional

import mujoco
import numpy as np
import tyro
from mujoco import rollout as mj_rollout

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import ppo_stabilize as ps  # noqa: E402


@dataclass
class Args:
    task: str = "cartpole"
    """task name from ppo_stabilize.TASKS"""
    num_envs: int = 128
    """parallel environments"""
    threads: Optional[int] = None
    """MuJoCo rollout threads and torch threads; None = all cores"""
    steps: int = 600
    """control steps per measurement"""
    train_iterations: int = 6
    """PPO iterations for the end-to-end figure (the first one is not timed)"""
    out: Optional[str] = None
    """also append the JSON line to this file"""


def best_of(fn, repeats=3):
    return min(fn() for _ in range(repeats))


def main(args: Args):
    if args.task not in ps.TASKS:
        sys.exit(f"error: unknown task {args.task!r}; choose one of: {', '.join(ps.TASKS)}")
    threads = args.threads or os.cpu_count() or 1
    task, N, S = ps.TASKS[args.task], args.num_envs, args.steps
    env = ps.StabilizeVecEnv(task, N, sim_threads=threads)
    env.reset(seed=0)
    m, sub = env.model, env.substeps
    start = env.state.copy()
    datas = [mujoco.MjData(m) for _ in range(threads)]
    models = [m] * N

    with mj_rollout.Rollout(nthread=threads) as pool:
        ctrl_long = np.zeros((N, S * sub, m.nu))
        out_long = np.zeros((N, S * sub, env.nstate))
        sens_long = np.zeros((N, S * sub, m.nsensordata))

        def raw_long():
            t = time.perf_counter()
            pool.rollout(models, datas, start, ctrl_long, skip_checks=True, nstep=S * sub, state=out_long,
                         sensordata=sens_long)
            return time.perf_counter() - t

        ctrl = np.zeros((N, sub, m.nu))
        out = np.zeros((N, sub, env.nstate))
        sens = np.zeros((N, sub, m.nsensordata))

        def raw_step():
            s = start.copy()
            t = time.perf_counter()
            for _ in range(S):
                pool.rollout(models, datas, s, ctrl, skip_checks=True, nstep=sub, state=out, sensordata=sens)
                s[:] = out[:, -1]
            return time.perf_counter() - t

        t_long, t_step = best_of(raw_long), best_of(raw_step)
    zeros = np.zeros((N, m.nu))

    def env_step():
        env.reset(seed=0)
        t = time.perf_counter()
        for _ in range(S):
            env.step(zeros)
        return time.perf_counter() - t

    t_env = best_of(env_step)
    env.close()

    # end-to-end: ppo_stabilize's own training loop, its SPS column (first iteration dropped)
    with tempfile.TemporaryDirectory() as tmp:
        argv = ["--task", args.task, "--num-envs", str(N), "--iterations", str(args.train_iterations),
                "--checkpoint-interval", str(10 ** 9), "--runs-dir", tmp, "--no-progress",
                "--sim-threads", str(threads), "--torch-threads", str(threads), "--eval-bank-size", "1"]
        train_args = tyro.cli(ps.Args, args=argv)
        cfg = ps.resolve_config(train_args)
        run_dir, _, _ = ps.prepare_run(train_args, cfg)
        with contextlib.redirect_stdout(io.StringIO()):
            ps.train(train_args, cfg, run_dir, None)
        with open(os.path.join(run_dir, "metrics.csv")) as f:
            rows = list(csv.DictReader(f))
        train_sps = float(np.mean([float(r["sps"]) for r in rows[1:]]))
        num_steps = cfg["num_steps"]
        hidden = cfg["hidden"]

    rec = dict(task=args.task, num_envs=N, threads=threads, substeps=sub, steps=S,
               mj_step_us=t_long / (N * S * sub) * 1e6 * threads,
               raw_long_sps=N * S / t_long, raw_step_sps=N * S / t_step, env_sps=N * S / t_env,
               train_sps=train_sps, train_num_steps=num_steps, train_hidden=hidden,
               machine=f"{platform.machine()} {os.cpu_count()} cores", mujoco=mujoco.__version__)
    rec["env_over_raw_step"] = rec["env_sps"] / rec["raw_step_sps"]
    rec["env_over_raw_long"] = rec["env_sps"] / rec["raw_long_sps"]
    rec["train_over_env"] = rec["train_sps"] / rec["env_sps"]
    print(f"{args.task}: {N} envs, {threads} threads, {sub} substeps per control step "
          f"(mj_step ~{rec['mj_step_us']:.2f} us per thread)")
    for key in ("raw_long_sps", "raw_step_sps", "env_sps", "train_sps"):
        print(f"  {key:13s} {rec[key]:12,.0f} control steps/s")
    print(f"  env/raw_step {rec['env_over_raw_step']:.2f}   env/raw_long {rec['env_over_raw_long']:.2f}   "
          f"train/env {rec['train_over_env']:.2f}")
    line = json.dumps(rec)
    print(line)
    if args.out:
        with open(args.out, "a") as f:
            f.write(line + "\n")


if __name__ == "__main__":
    main(tyro.cli(Args))
