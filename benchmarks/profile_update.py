"""Where ppo_update's time goes (a benchmark that prints figures, not a test; run it on an idle machine): one CPU-preset
update of cartpole's shape (76,800 samples, 5 epochs x 4 minibatches, [64, 64] ELU actor and critic) on random data,
timed 5 times, then torch's profiler over one more update, by operator.

  python benchmarks/profile_update.py --threads 2
"""

import os
import sys
import time
from dataclasses import dataclass

import torch
import tyro
from torch.profiler import ProfilerActivity, profile

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import ppo_stabilize as ps  # noqa: E402


@dataclass
class Args:
    threads: int = 2
    """torch threads (the update's --torch-threads)"""
    obs_dim: int = 5
    """observation size (cartpole: 5)"""
    rows: int = 76800
    """samples per update (CPU preset: 128 envs x 600 steps)"""
    repeats: int = 5
    """timed updates before the profiled one"""


def main(args: Args):
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ps.resolve_config(ps.Args(task="cartpole"))
    agent = ps.Agent(args.obs_dim, 1, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg["learning_rate"])
    n = args.rows
    batch = dict(
        obs=torch.randn(n, args.obs_dim),
        actions=torch.randn(n, 1),
        mu=torch.randn(n, 1) * 0.1,
        sigma=torch.full((n, 1), cfg["init_std"]),
        advantages=torch.randn(n),
        log_prob=torch.randn(n) - 1,
        values=torch.randn(n),
        returns=torch.randn(n),
    )
    generator = torch.Generator().manual_seed(0)
    ps.ppo_update(agent, optimizer, batch, cfg, cfg["learning_rate"], generator)  # warm-up
    times = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        ps.ppo_update(agent, optimizer, batch, cfg, cfg["learning_rate"], generator)
        times.append(time.perf_counter() - started)
    print(f"ppo_update, {n} rows, {args.threads} threads: {', '.join(f'{t:.3f}' for t in sorted(times))} s")
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        ps.ppo_update(agent, optimizer, batch, cfg, cfg["learning_rate"], generator)
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


if __name__ == "__main__":
    main(tyro.cli(Args))
