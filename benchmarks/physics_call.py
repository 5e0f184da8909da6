"""The MuJoCo call of one control step, as a training loop makes it: mujoco.rollout's own thread pool against
ppo_stabilize's PhysicsThreads, back to back and with other work between the calls (a benchmark that prints
figures, not a test).

  python benchmarks/physics_call.py --task cartpole --threads 2 --out results/speed/round2/physics_call.jsonl

Between two calls a training loop runs the policy, the normalizer and the env's numpy work (about 0.2-1 ms per
step on the planar tasks); --gaps-us emulates that with torch work of that many microseconds on one thread, as
the rollout's policy step runs. The two ways are measured in interleaved blocks of --block calls, --blocks times;
each figure is the median over blocks of the mean call time, with the spread (max - min) / median. Both compute
the same numbers (tests/test_ppo_stabilize.py); only the threading differs: the pool's workers sleep between calls
and are woken by each one, PhysicsThreads' caller starts at once and its helpers take chunks when they wake.
"""

import json
import os
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import mujoco
import numpy as np
import torch
import tyro
from mujoco import rollout as mj_rollout

import ppo_stabilize as ps
from stabilize_utils.cli import refuse
from stabilize_utils.threads import PhysicsThreads


@dataclass
class Args:
    task: str = "cartpole"
    """task name from ppo_stabilize.TASKS"""
    num_envs: int = 128
    """parallel environments"""
    threads: int = 2
    """threads of the physics call (the pool's workers; PhysicsThreads' caller and helpers)"""
    gaps_us: Tuple[int, ...] = (0, 300, 1000)
    """microseconds of one-thread torch work between two calls (0: back to back)"""
    block: int = 50
    """calls per timed block"""
    blocks: int = 8
    """blocks per way and gap (interleaved)"""
    out: Optional[str] = None
    """also append the JSON lines to this file"""


def busy(us: int, x: torch.Tensor, w: torch.Tensor):
    """About `us` microseconds of small torch ops, as a policy step on 128 rows."""
    started = time.perf_counter()
    while time.perf_counter() - started < us * 1e-6:
        torch.nn.functional.elu(x @ w)


def main(args: Args):
    if args.task not in ps.TASKS:
        refuse(f"unknown task {args.task!r}; choose one of: {', '.join(ps.TASKS)}")
    if args.threads < 1 or args.num_envs < 1 or args.block < 1 or args.blocks < 1 or min(args.gaps_us) < 0:
        refuse("--threads, --num-envs, --block and --blocks must be >= 1 and --gaps-us >= 0")
    env = ps.StabilizeVecEnv(ps.TASKS[args.task], args.num_envs, sim_threads=1)
    env.reset(seed=0)
    m, N, sub = env.model, args.num_envs, env.substeps
    rng = np.random.default_rng(0)
    state = env.state.copy()
    ctrl = np.repeat(rng.uniform(-1, 1, (N, 1, m.nu)), sub, axis=1)
    out, sensors = np.zeros((N, sub, env.nstate)), np.zeros((N, sub, m.nsensordata))
    pool, datas = mj_rollout.Rollout(nthread=args.threads), [mujoco.MjData(m) for _ in range(args.threads)]
    threads = PhysicsThreads(m, N, args.threads)

    def pool_call():
        pool.rollout([m] * N, datas, state, ctrl, skip_checks=True, nstep=sub, state=out, sensordata=sensors)

    def threads_call():
        threads.step(state, ctrl, sub, out, sensors)

    ways = {"rollout_pool": pool_call, "physics_threads": threads_call}
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    x, w = torch.randn(N, 64), torch.randn(64, 64)
    records = []
    try:
        for gap in args.gaps_us:
            means = {name: [] for name in ways}
            for _ in range(args.blocks):
                for name, call in ways.items():
                    spent = 0.0
                    for _ in range(args.block):
                        started = time.perf_counter()
                        call()
                        spent += time.perf_counter() - started
                        busy(gap, x, w)
                    means[name].append(spent / args.block * 1e6)
            rec = dict(
                task=args.task,
                num_envs=N,
                threads=args.threads,
                substeps=sub,
                gap_us=gap,
                block=args.block,
                blocks=args.blocks,
                machine=f"{os.uname().machine} {os.cpu_count()} cores",
                mujoco=mujoco.__version__,
            )
            for name, values in means.items():
                rec[f"{name}_us"] = float(np.median(values))
                rec[f"{name}_spread"] = float((max(values) - min(values)) / np.median(values))
            rec["threads_over_pool"] = rec["physics_threads_us"] / rec["rollout_pool_us"]
            print(
                f"{args.task}, {N} envs, {args.threads} threads, gap {gap} us: rollout pool "
                f"{rec['rollout_pool_us']:.0f} us ({rec['rollout_pool_spread']:.0%}), PhysicsThreads "
                f"{rec['physics_threads_us']:.0f} us ({rec['physics_threads_spread']:.0%}), "
                f"ratio {rec['threads_over_pool']:.2f}"
            )
            records.append(rec)
    finally:
        torch.set_num_threads(torch_threads)
        threads.close()
        pool.close()
        env.close()
    if args.out:
        with open(args.out, "a") as f:
            for rec in records:
                f.write(json.dumps(rec) + "\n")
    return records


if __name__ == "__main__":
    main(tyro.cli(Args))
