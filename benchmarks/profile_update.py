"""Where ppo_update's time goes (a benchmark that prints figures, not a test; run it on an idle machine): one CPU-preset
update of cartpole's shape (76,800 samples, 5 epochs x 4 minibatches, [64, 64] ELU actor and critic) on random data,
timed 5 times, then torch's profiler over one more update, by operator.

With --levers, instead of the profile: what the two levers that change only rounding would buy (the
update is compute, matrix products and ELU, so a pure speed change cannot lift train / env above its ceiling):

1. torch.compile (inductor, C++ codegen) of the actor and the critic: the same network and weights, fused kernels.
   Prints the first compiled update's time (it compiles), ppo_update's time eager vs compiled (interleaved) and how
   far one update from the same weights and batch moves their weights apart.
2. ELU written from exp (max(x, exp(min(x, 0)) - 1), a custom autograd function) instead of torch's expm1 kernel,
   forward and forward+backward on one minibatch's hidden layer.

  python benchmarks/profile_update.py --threads 2
  python benchmarks/profile_update.py --threads 2 --levers
"""

import time
from dataclasses import dataclass

import torch
import tyro
from torch.profiler import ProfilerActivity, profile

import ppo_stabilize as ps


@dataclass
class Args:
    threads: int = 2
    """torch threads (the update's --torch-threads)"""
    obs_dim: int = 5
    """observation size (cartpole: 5)"""
    rows: int = 76800
    """samples per update (CPU preset: 128 envs x 600 steps)"""
    repeats: int = 5
    """timed updates before the profiled one (--levers: per variant)"""
    levers: bool = False
    """measure torch.compile and an exp-based ELU against the eager update instead of profiling it"""


class ExpELU(torch.autograd.Function):
    """ELU (alpha 1) from exp: for x <= 0 exp(x) - 1 >= x, for x > 0 exp(0) - 1 = 0 < x; d/dx = min(y, 0) + 1."""

    @staticmethod
    def forward(ctx, x):
        y = torch.maximum(torch.exp(torch.clamp_max(x, 0.0)).sub_(1.0), x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return grad * (y.clamp_max(0.0) + 1.0)


def random_batch(n: int, obs_dim: int, init_std: float) -> dict:
    """A CPU-preset-sized batch of ppo_update's inputs, random (the update's cost does not depend on the values)."""
    return dict(
        obs=torch.randn(n, obs_dim),
        actions=torch.randn(n, 1),
        mu=torch.randn(n, 1) * 0.1,
        sigma=torch.full((n, 1), init_std),
        advantages=torch.randn(n),
        log_prob=torch.randn(n) - 1,
        values=torch.randn(n),
        returns=torch.randn(n),
    )


def median_ms(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return 1e3 * sorted(times)[len(times) // 2]


def profile_update(args: Args, cfg: dict, batch: dict):
    agent = ps.Agent(args.obs_dim, 1, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg["learning_rate"])
    generator = torch.Generator().manual_seed(0)
    ps.ppo_update(agent, optimizer, batch, cfg, cfg["learning_rate"], generator)  # warm-up
    times = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        ps.ppo_update(agent, optimizer, batch, cfg, cfg["learning_rate"], generator)
        times.append(time.perf_counter() - started)
    print(f"ppo_update, {args.rows} rows, {args.threads} threads: {', '.join(f'{t:.3f}' for t in sorted(times))} s")
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        ps.ppo_update(agent, optimizer, batch, cfg, cfg["learning_rate"], generator)
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


def measure_levers(args: Args, cfg: dict, batch: dict):
    eager = ps.Agent(args.obs_dim, 1, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])
    compiled = ps.Agent(args.obs_dim, 1, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])
    compiled.load_state_dict(eager.state_dict())
    compiled.actor, compiled.critic = torch.compile(compiled.actor), torch.compile(compiled.critic)
    optimizers = {
        name: torch.optim.Adam(agent.parameters(), lr=cfg["learning_rate"])
        for name, agent in (("eager", eager), ("compiled", compiled))
    }

    def update(name, agent):
        ps.ppo_update(agent, optimizers[name], batch, cfg, cfg["learning_rate"], torch.Generator().manual_seed(0))

    update("eager", eager)
    started = time.perf_counter()
    update("compiled", compiled)  # the first call compiles the forward and backward graphs
    compile_s = time.perf_counter() - started
    moved = max((a - b).abs().max().item() for a, b in zip(eager.parameters(), compiled.parameters()))
    times = {"eager": [], "compiled": []}
    for _ in range(args.repeats):
        for name, agent in (("eager", eager), ("compiled", compiled)):
            started = time.perf_counter()
            update(name, agent)
            times[name].append(time.perf_counter() - started)
    med = {name: sorted(t)[len(t) // 2] for name, t in times.items()}
    print(f"# ppo_update, {args.rows} rows, [64, 64] ELU, {args.threads} threads, median of {args.repeats}")
    print(f"first compiled update (compiles): {compile_s:.1f} s")
    for name, t in times.items():
        print(f"{name}: median {med[name]:.3f} s (all: {', '.join(f'{x:.3f}' for x in sorted(t))})")
    print(f"compiled / eager: {med['compiled'] / med['eager']:.2f}")
    print(f"largest weight difference after one update from the same weights and batch: {moved:.2e}")

    x = torch.randn(args.rows // cfg["minibatches"], cfg["hidden"][0])
    print(f"\n# ELU on one minibatch's hidden layer ({tuple(x.shape)}), median of 20, ms")
    for name, elu in (("torch elu (expm1)", torch.nn.functional.elu), ("ExpELU (exp)", ExpELU.apply)):
        xg = x.clone().requires_grad_()

        def forward_backward(elu=elu, xg=xg):
            elu(xg).backward(torch.ones_like(x))

        print(
            f"{name}: forward {median_ms(lambda elu=elu: elu(x), 20):.3f}, "
            f"forward+backward {median_ms(forward_backward, 20):.3f}"
        )
    diff = (torch.nn.functional.elu(x) - ExpELU.apply(x)).abs().max().item()
    print(f"largest |torch elu - ExpELU|: {diff:.2e}")


def main(args: Args):
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    cfg = ps.resolve_config(ps.Args(task="cartpole"))
    batch = random_batch(args.rows, args.obs_dim, cfg["init_std"])
    (measure_levers if args.levers else profile_update)(args, cfg, batch)


if __name__ == "__main__":
    main(tyro.cli(Args))
