"""Torch operators per control step of the warp backend, physics aside (a benchmark that prints figures, not a test).

  python benchmarks/step_ops.py --task humanoid
  python benchmarks/step_ops.py --all-tasks --out ops.jsonl

WarpVecEnv.step runs MuJoCo Warp's physics (Warp kernels, one CUDA graph on a GPU) and around it torch operators:
the action clamp, divergence checks, speed clamps, observation, reward, success and the autoresets. Each eager
operator is at least one kernel launch on a GPU, so their number, not MuJoCo Warp, bounds a small env step there.
This counts them (aten operators seen by a TorchDispatchMode, on Warp's CPU device, zero actions), per step and by
operator, over --steps steps after --warmup; "not views" leaves out the operators that only make views. Count
before and after a change with an export of the older commit:

  mkdir /tmp/before && git archive BEFORE_COMMIT | tar -x -C /tmp/before
  cp benchmarks/step_ops.py /tmp/before/benchmarks/
  (cd /tmp/before && PYTHONPATH=. python benchmarks/step_ops.py --all-tasks --out /tmp/before_ops.jsonl)
  python benchmarks/step_ops.py --all-tasks --out /tmp/after_ops.jsonl
"""

import collections
import json
from dataclasses import dataclass
from typing import Optional

import torch
from torch.utils._python_dispatch import TorchDispatchMode

import ppo_stabilize as ps
from stabilize_utils.cli import parse_cli


@dataclass
class Args:
    task: ps.TaskName = "cartpole"
    """task to count"""
    all_tasks: bool = False
    """count every task"""
    num_envs: int = 64
    """worlds (the count does not depend on it)"""
    steps: int = 20
    """counted steps"""
    warmup: int = 3
    """steps before counting"""
    top: int = 8
    """operators listed by count"""
    out: Optional[str] = None
    """append one JSON line per task here"""


# operators that make views (no kernel on a GPU); the others compute (at least one kernel launch each when eager)
VIEWS = {
    "aten.view", "aten._unsafe_view", "aten.select", "aten.slice", "aten.permute", "aten.expand", "aten.unsqueeze",
    "aten.squeeze", "aten.t", "aten.transpose", "aten.alias", "aten.as_strided", "aten.detach", "aten.unbind",
    "aten.split", "aten.reshape", "aten.diagonal",
}  # fmt: skip


class OpCounter(TorchDispatchMode):
    def __init__(self):
        super().__init__()
        self.counts = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.counts[str(func.overloadpacket)] += 1
        return func(*args, **(kwargs or {}))


def count(task_name: str, args: Args) -> dict:
    cfg = ps.resolve_config(ps.Args(task=task_name, sim="warp", device="cpu"))
    env = ps.env_for(cfg, args.num_envs, sim="warp", device="cpu")
    env.reset(seed=0)
    zeros = torch.zeros(args.num_envs, env.single_action_space.shape[0])
    for _ in range(args.warmup):
        env.step(zeros)
    counter = OpCounter()
    with counter:
        for _ in range(args.steps):
            env.step(zeros)
    env.close()
    per_step = {op: n / args.steps for op, n in counter.counts.most_common()}
    computing = sum(n for op, n in per_step.items() if op not in VIEWS)
    return dict(
        task=task_name,
        num_envs=args.num_envs,
        ops_per_step=sum(per_step.values()),
        computing_ops_per_step=computing,
        by_op=per_step,
    )


def main(args: Args):
    for task_name in ps.TASKS if args.all_tasks else [args.task]:
        rec = count(task_name, args)
        top = ", ".join(f"{op} {n:g}" for op, n in list(rec["by_op"].items())[: args.top])
        print(
            f"{task_name}: {rec['ops_per_step']:g} torch ops per step, {rec['computing_ops_per_step']:g} of them not"
            f" views ({top})",
            flush=True,
        )
        if args.out:
            with open(args.out, "a") as f:
                f.write(json.dumps(rec) + "\n")


if __name__ == "__main__":
    main(parse_cli(Args))
