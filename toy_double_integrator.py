# toy_double_integrator.py: Appendix E of the paper, measured, and its generalization to chains of integrators.
#
#   python toy_double_integrator.py                      # d = 2: PPO with (q, v) vs q only, analysis, figure, JSON
#   python toy_double_integrator.py --mode chain --order 3 --obs-order 2 --seed 1   # one chain run
#   python toy_double_integrator.py --mode table         # d = 2, 3, 4 x every k x seeds: does PPO stabilize?
#
# The plant (eq. toy_dynamics): q_{t+1} = q_t + v_t, v_{t+1} = v_t + a_t, reward R_t = -q_t^2 (no velocity term).
# Generalized (--order d): x = (q, q', ..., q^(d-1)), x_{t+1}[i] = x_t[i] + x_t[i+1], x_{t+1}[d-1] = x_t[d-1] + a_t,
# reward -q^2 only; --obs-order k keeps only the first k components in the policy's observation (k = d: full state).
#
# Layout: Args -> analytic results (eqs. toy_optimal_policy_trajectory, toy_local_qva, toy_full_observation_gradient,
# toy_gradient_cancellation) -> batched torch plant -> agent -> PPO -> evaluation -> the three modes -> main.
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, replace
from typing import Literal, Optional, Tuple, get_args

import numpy as np
import torch
import torch.nn as nn

from stabilize_utils.cli import ConfigError, committed_record_reason, parse_cli, real_path, unwritable_reason
from stabilize_utils.run_folder import other_settings_reason

Mode = Literal["pair", "chain", "table"]


@dataclass
class Args:
    mode: Mode = "pair"
    """'pair': d = 2, full vs q-only observation with the Appendix E analysis and figure; 'chain': one run of
    --order/--obs-order; 'table': every k for each order in --orders, over --seeds"""
    order: int = 2
    """d, the number of chained integrators (d = 2: the double integrator)"""
    obs_order: Optional[int] = None
    """k, how many of (q, q', ..., q^(d-1)) the policy observes (None: all d)"""
    theta: float = 1.0
    """q0 ~ U[-theta, theta]"""
    nu: float = 1.0
    """v0 (and every higher derivative) ~ U[-nu, nu]"""
    horizon: int = 32
    """training episode length T (>= 2); rollouts bootstrap V(x_T), the objective is discounted infinite-horizon"""
    eval_horizon: int = 64
    """evaluation length; a trajectory is stabilized if ||x_t||_inf < --tolerance over its whole second half"""
    tolerance: float = 0.05
    """stabilization tolerance on every state component"""
    state_bound: float = 10.0
    """every state component is clipped to [-bound, bound] (keeps unstable policies' rewards finite)"""
    gamma: float = 0.99
    """discount"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    num_envs: int = 512
    """parallel plants per PPO iteration (each runs one full episode)"""
    iterations: int = 150
    """PPO iterations per run"""
    learning_rate: float = 1e-3
    """Adam learning rate"""
    epochs: int = 5
    """PPO epochs per iteration"""
    minibatches: int = 4
    """minibatches per epoch"""
    clip_param: float = 0.2
    """PPO ratio clip"""
    init_std: float = 0.5
    """initial action std (state-independent, learned)"""
    hidden: Tuple[int, ...] = (64, 64)
    """hidden widths of actor and critic (tanh)"""
    eval_bank_size: int = 512
    """fixed initial states for evaluation (one fixed seed)"""
    seed: int = 0
    """seed (modes pair and chain)"""
    seeds: Tuple[int, ...] = (0, 1, 2)
    """seeds of the table mode"""
    orders: Tuple[int, ...] = (2, 3, 4)
    """orders d of the table mode"""
    out_dir: str = "runs/toy"
    """where JSON, PNG and TensorBoard logs go (the committed records: --out-dir results/toy --overwrite)"""
    overwrite: bool = False
    """replace a committed record under results/ (refused without it)"""
    torch_threads: Optional[int] = None
    """torch intra-op threads (None: all cores)"""


def validate(args: Args) -> None:
    if args.mode not in get_args(Mode):  # tyro refuses other modes; this guards Args built in Python
        raise ConfigError(f"unknown --mode {args.mode!r}; choose one of: {', '.join(get_args(Mode))}")
    orders = args.orders if args.mode == "table" else (args.order,)
    for d in orders:
        if d < 1:
            raise ConfigError(f"order d must be >= 1, got {d}")
    if args.obs_order is not None and not 1 <= args.obs_order <= args.order:
        raise ConfigError(f"--obs-order k must satisfy 1 <= k <= d = {args.order}, got {args.obs_order}")
    for name in ("theta", "nu", "tolerance", "state_bound", "learning_rate", "init_std", "clip_param"):
        if not getattr(args, name) > 0:
            raise ConfigError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    for name in ("num_envs", "iterations", "epochs", "minibatches", "eval_bank_size"):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.horizon < 2 or args.eval_horizon < 2:
        raise ConfigError(f"--horizon and --eval-horizon must be >= 2, got {args.horizon}, {args.eval_horizon}")
    if not 0 < args.gamma <= 1:
        raise ConfigError(f"--gamma must be in (0, 1], got {args.gamma}")
    if args.mode == "pair" and args.order != 2:
        raise ConfigError(f"--mode pair is the double integrator (d = 2); got --order {args.order}; use --mode chain")
    if args.num_envs * args.horizon % args.minibatches:
        raise ConfigError(
            f"num_envs * horizon = {args.num_envs * args.horizon} is not divisible by --minibatches "
            f"{args.minibatches}; the remainder would be silently dropped from every epoch"
        )
    problem = unwritable_reason(args.out_dir)
    if problem:
        raise ConfigError(f"--out-dir {args.out_dir}: {problem}; give a writable directory, or one that can be created")
    name = record_name(args)
    problem = committed_record_reason(args.out_dir, record_files(args), args.overwrite)
    if problem:
        raise ConfigError(f"--out-dir {args.out_dir}: {problem} (nothing was written)")
    recorded = None
    if os.path.exists(os.path.join(args.out_dir, name)):
        with open(os.path.join(args.out_dir, name)) as f:
            recorded = json.load(f).get("config")
    settings = {k: v for k, v in asdict(args).items() if k not in RUNTIME_FIELDS}
    recorded = None if recorded is None else {k: v for k, v in recorded.items() if k not in RUNTIME_FIELDS}
    problem = other_settings_reason(args.out_dir, (name,), json.loads(json.dumps(settings)), recorded)
    if problem:
        raise ConfigError(f"--out-dir {args.out_dir}: {problem}; give another --out-dir (nothing was written)")


RUNTIME_FIELDS = ("out_dir", "overwrite", "threads", "torch_threads")  # not settings of the records


def recorded_config(args: Args) -> dict:
    """The settings a record keeps: every field but where it was written (a machine's path) and --overwrite."""
    return {k: v for k, v in asdict(args).items() if k not in ("out_dir", "overwrite")}


def record_name(args: Args) -> str:
    """The JSON record a mode writes (its PNG / table beside it)."""
    if args.mode == "pair":
        return f"double_integrator_s{args.seed}.json"
    if args.mode == "chain":
        return f"chain_d{args.order}_k{args.obs_order or args.order}_s{args.seed}.json"
    return "chain_table.json"


# ----------------------------------------------------------------------------------------------------------------
# Analytic results (Appendix E)
# ----------------------------------------------------------------------------------------------------------------
def optimal_action(q, v):
    # eq. toy_optimal_policy_trajectory: a* = -q - 2v sends (q0, v0) -> (q0 + v0, -q0 - v0) -> (0, 0)
    return -q - 2.0 * v


def optimal_return(theta: float, nu: float, gamma: float) -> float:
    # J* = -E[q0^2 + gamma (q0 + v0)^2] with q0 ~ U[-theta, theta], v0 ~ U[-nu, nu] independent
    return -(theta**2 / 3.0 + gamma * (theta**2 / 3.0 + nu**2 / 3.0))


def q_only_optimal_mean(q, mean_v_given_q):
    # eq. toy_gradient_cancellation: mu_q*(q) = -q - 2 E[v | q]
    return -q - 2.0 * mean_v_given_q


def irreducible_error(var_v_given_q):
    # E[(mu_q* - a*)^2 | q] = 4 Var(v | q)
    return 4.0 * var_v_given_q


def local_advantage(a, mu, sigma, a_star):
    # eq. toy_local_qva: A~ = -(a - a*)^2 + (mu - a*)^2 + sigma^2
    return -((a - a_star) ** 2) + (mu - a_star) ** 2 + sigma**2


def ppo_mean_gradient_mc(q: float, v: float, mu: float, sigma: float, n: int, generator: torch.Generator) -> float:
    """eq. toy_full_observation_gradient by Monte Carlo: the gradient of the PPO surrogate E[rho * A~] with respect
    to the policy mean, at rho = 1 (mu = mu_old), through autograd. The paper's value is 2 (a* - mu)."""
    mu_param = torch.tensor(mu, dtype=torch.float64, requires_grad=True)
    a = mu + sigma * torch.randn(n, generator=generator, dtype=torch.float64)
    old = torch.distributions.Normal(torch.tensor(mu, dtype=torch.float64), sigma)
    new = torch.distributions.Normal(mu_param, sigma)
    ratio = torch.exp(new.log_prob(a) - old.log_prob(a))
    surrogate = (ratio * local_advantage(a, mu, sigma, optimal_action(q, v))).mean()
    surrogate.backward()
    return mu_param.grad.item()


# ----------------------------------------------------------------------------------------------------------------
# Batched plant: chain of d integrators, reward -q^2
# ----------------------------------------------------------------------------------------------------------------
def sample_initial(generator: torch.Generator, n: int, d: int, theta: float, nu: float) -> torch.Tensor:
    x = (2 * torch.rand(n, d, generator=generator) - 1) * nu
    x[:, 0] = (2 * torch.rand(n, generator=generator) - 1) * theta
    return x


def plant_step(x: torch.Tensor, a: torch.Tensor, bound: float) -> torch.Tensor:
    nxt = x.clone()
    nxt[:, :-1] = x[:, :-1] + x[:, 1:]
    nxt[:, -1] = x[:, -1] + a
    return nxt.clamp(-bound, bound)


# ----------------------------------------------------------------------------------------------------------------
# Agent and PPO (clipped surrogate, GAE, critic on the same observation)
# ----------------------------------------------------------------------------------------------------------------
def mlp(i, hidden, o):
    layers, d = [], i
    for h in hidden:
        layers += [nn.Linear(d, h), nn.Tanh()]
        d = h
    return nn.Sequential(*layers, nn.Linear(d, o))


class Agent(nn.Module):
    def __init__(self, obs_dim: int, hidden, init_std: float):
        super().__init__()
        self.actor, self.critic = mlp(obs_dim, hidden, 1), mlp(obs_dim, hidden, 1)
        self.log_std = nn.Parameter(torch.tensor(math.log(init_std)))

    def dist(self, obs):
        return torch.distributions.Normal(self.actor(obs).squeeze(-1), self.log_std.exp())

    def value(self, obs):
        return self.critic(obs).squeeze(-1)


def gae(rewards, values, last_value, gamma, lam):
    adv, nxt_adv, nxt_v = torch.zeros_like(rewards), torch.zeros_like(last_value), last_value
    for t in reversed(range(rewards.shape[0])):
        delta = rewards[t] + gamma * nxt_v - values[t]
        nxt_adv = delta + gamma * lam * nxt_adv
        adv[t], nxt_v = nxt_adv, values[t]
    return adv + values, adv


def train(args: Args, d: int, k: int, seed: int, writer=None) -> Agent:
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    agent = Agent(k, args.hidden, args.init_std)
    opt = torch.optim.Adam(agent.parameters(), lr=args.learning_rate)
    N, T = args.num_envs, args.horizon
    for it in range(args.iterations):
        x = sample_initial(gen, N, d, args.theta, args.nu)
        obs_buf, act_buf, logp_buf, rew_buf, val_buf = [], [], [], [], []
        with torch.no_grad():
            for _ in range(T):
                obs = x[:, :k]
                dist = agent.dist(obs)
                a = dist.sample()
                obs_buf.append(obs)
                act_buf.append(a)
                logp_buf.append(dist.log_prob(a))
                val_buf.append(agent.value(obs))
                rew_buf.append(-(x[:, 0] ** 2))  # R_t = -q_t^2
                x = plant_step(x, a, args.state_bound)
            last_value = agent.value(x[:, :k])  # the episode is a window of an infinite-horizon problem
        rewards, values = torch.stack(rew_buf), torch.stack(val_buf)
        returns, adv = gae(rewards, values, last_value, args.gamma, args.gae_lambda)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        b_obs, b_act = torch.cat(obs_buf), torch.cat(act_buf)
        b_logp, b_ret, b_adv = torch.cat(logp_buf), returns.reshape(-1), adv.reshape(-1)
        mb = b_obs.shape[0] // args.minibatches
        for _ in range(args.epochs):
            perm = torch.randperm(b_obs.shape[0], generator=gen)
            for j in range(args.minibatches):
                idx = perm[j * mb : (j + 1) * mb]
                dist = agent.dist(b_obs[idx])
                ratio = torch.exp(dist.log_prob(b_act[idx]) - b_logp[idx])
                surr = -torch.min(
                    ratio * b_adv[idx], ratio.clamp(1 - args.clip_param, 1 + args.clip_param) * b_adv[idx]
                ).mean()
                v_loss = (agent.value(b_obs[idx]) - b_ret[idx]).square().mean()
                opt.zero_grad()
                (surr + 0.5 * v_loss).backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 1.0)
                opt.step()
        if writer is not None:
            disc = (args.gamma ** torch.arange(T)).unsqueeze(1)
            writer.add_scalar("train/mean_discounted_return", (disc * rewards).sum(0).mean().item(), it)
            writer.add_scalar("train/mean_abs_q_last", x[:, 0].abs().mean().item(), it)
            writer.add_scalar("loss/value_loss", v_loss.item(), it)
            writer.add_scalar("loss/policy_loss", surr.item(), it)
            writer.add_scalar("train/action_std", agent.log_std.exp().item(), it)
    return agent


# ----------------------------------------------------------------------------------------------------------------
# Evaluation: deterministic mean policy on a fixed bank
# ----------------------------------------------------------------------------------------------------------------
EVAL_SEED = 12345


@torch.no_grad()
def rollout_mean_policy(policy, x0: torch.Tensor, k: int, steps: int, bound: float) -> torch.Tensor:
    """States [steps + 1, N, d] under a = policy(x[:, :k])."""
    xs = [x0]
    x = x0
    for _ in range(steps):
        x = plant_step(x, policy(x[:, :k]), bound)
        xs.append(x)
    return torch.stack(xs)


def stabilized(xs: torch.Tensor, tolerance: float) -> torch.Tensor:
    """Per trajectory of states xs [H + 1, N, d] (x_0 .. x_H): is every component of every x_t with t > H // 2 (the
    second half, H - H // 2 states) strictly inside (-tolerance, tolerance)?"""
    second_half = xs[(xs.shape[0] - 1) // 2 + 1 :]
    return (second_half.abs().max(dim=2).values < tolerance).all(dim=0)


STABILIZING_SHARE = 0.9  # the chain table's rule: a seed stabilizes when >= 90 % of the bank is stabilized


def stabilizes(stabilized_fraction: float) -> bool:
    return stabilized_fraction >= STABILIZING_SHARE


def evaluate(args: Args, policy, d: int, k: int) -> dict:
    x0 = sample_initial(torch.Generator().manual_seed(EVAL_SEED), args.eval_bank_size, d, args.theta, args.nu)
    xs = rollout_mean_policy(policy, x0, k, args.eval_horizon, args.state_bound)
    q = xs[:-1, :, 0]
    disc = (args.gamma ** torch.arange(args.eval_horizon, dtype=torch.float32)).unsqueeze(1)
    ret = (-(q**2) * disc).sum(0)
    # float64 mean: k / n exact enough that the 90 % rule holds at k / n = 0.9 (float32 9 / 10 is 0.89999998)
    return dict(
        discounted_return=ret.mean().item(),
        stabilized_fraction=stabilized(xs, args.tolerance).double().mean().item(),
        final_abs_q=xs[-1, :, 0].abs().mean().item(),
        final_state_norm=xs[-1].abs().max(1).values.mean().item(),
    )


def mean_policy(agent: Agent):
    return lambda obs: agent.actor(obs).squeeze(-1)


# ----------------------------------------------------------------------------------------------------------------
# Modes
# ----------------------------------------------------------------------------------------------------------------
def make_writer(args, name):
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(os.path.join(args.out_dir, "tb", name))


def pair_mode(args: Args) -> dict:
    """d = 2: PPO with (q, v) and with q only, against Appendix E's formulas."""
    t0 = time.time()
    full = train(args, 2, 2, args.seed, make_writer(args, f"pair_full_s{args.seed}"))
    qonly = train(args, 2, 1, args.seed, make_writer(args, f"pair_qonly_s{args.seed}"))
    j_star = optimal_return(args.theta, args.nu, args.gamma)
    res = dict(config=recorded_config(args), J_star_analytic=j_star, wall_s=None)
    res["optimal"] = evaluate(args, lambda o: optimal_action(o[:, 0], o[:, 1]), 2, 2)
    res["full"] = evaluate(args, mean_policy(full), 2, 2)
    res["q_only"] = evaluate(args, mean_policy(qonly), 2, 1)

    # learned mean action vs a* on a (q, v) grid
    qg, vg = torch.meshgrid(
        torch.linspace(-args.theta, args.theta, 41), torch.linspace(-args.nu, args.nu, 41), indexing="ij"
    )
    with torch.no_grad():
        mu_full = full.actor(torch.stack([qg, vg], -1).reshape(-1, 2)).reshape(41, 41)
        mu_q = qonly.actor(qg[:, :1]).squeeze(-1)  # [41]
    a_star = optimal_action(qg, vg)
    res["full"]["grid_rmse_vs_a_star"] = (mu_full - a_star).square().mean().sqrt().item()

    # q-only: on the states its own policy visits, E[(mu - a*)^2 | q] against 4 Var(v | q), per q bin
    gen = torch.Generator().manual_seed(EVAL_SEED + 1)
    x0 = sample_initial(gen, 20000, 2, args.theta, args.nu)
    xs = rollout_mean_policy(mean_policy(qonly), x0, 1, args.horizon, args.state_bound).reshape(-1, 2)
    with torch.no_grad():
        mu_visited = qonly.actor(xs[:, :1]).squeeze(-1)
    edges = torch.linspace(-args.theta, args.theta, 21)
    bins = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (xs[:, 0] >= lo) & (xs[:, 0] < hi)
        if m.sum() < 50:
            continue
        q_b, v_b, mu_b = xs[m, 0], xs[m, 1], mu_visited[m]
        bins.append(
            dict(
                q=float((lo + hi) / 2),
                n=int(m.sum()),
                mean_v=v_b.mean().item(),
                var_v=v_b.var().item(),
                measured_sq_error=(mu_b - optimal_action(q_b, v_b)).square().mean().item(),
                predicted_4var=irreducible_error(v_b.var().item()),
                mu=mu_b.mean().item(),
                mu_q_star=q_only_optimal_mean(q_b.mean(), v_b.mean()).item(),
            )
        )
    res["q_only"]["residual_bins"] = bins
    meas = np.array([b["measured_sq_error"] for b in bins])
    pred = np.array([b["predicted_4var"] for b in bins])
    res["q_only"]["residual_measured_over_predicted"] = float(meas.sum() / max(pred.sum(), 1e-12))

    # eq. toy_full_observation_gradient: PPO surrogate mean-gradient vs 2 (a* - mu)
    g = torch.Generator().manual_seed(7)
    checks = []
    for q, v, mu in [(0.5, -0.3, 0.0), (-0.8, 0.6, 0.4), (0.1, 0.9, -1.5), (1.0, 1.0, -3.0)]:
        mc = ppo_mean_gradient_mc(q, v, mu, 0.5, 400000, g)
        checks.append(dict(q=q, v=v, mu=mu, sigma=0.5, mc_gradient=mc, predicted=2 * (optimal_action(q, v) - mu)))
    res["gradient_check"] = checks
    res["wall_s"] = time.time() - t0
    plot_pair(args, res, qg, vg, mu_full, mu_q, full, qonly)
    return res


def plot_pair(args, res, qg, vg, mu_full, mu_q, full, qonly):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 4, figsize=(19, 4.2))
    a_star = optimal_action(qg, vg)
    im = ax[0].contourf(qg.numpy(), vg.numpy(), (mu_full - a_star).numpy(), levels=21, cmap="RdBu_r")
    fig.colorbar(im, ax=ax[0])
    ax[0].set(title=f"full obs: mu(q,v) - a*  (RMSE {res['full']['grid_rmse_vs_a_star']:.3f})", xlabel="q", ylabel="v")
    q1 = qg[:, 0].numpy()
    for v in (-args.nu, 0.0, args.nu):
        ax[1].plot(q1, optimal_action(q1, v), "k:", lw=1)
    ax[1].plot(q1, mu_q.numpy(), "C3", lw=2, label="q-only mu(q)")
    ax[1].plot(q1, -q1, "C0--", label="-q (= mu_q* when E[v|q] = 0)")
    ax[1].set(title="q-only mean action; dotted: a*(q, v) for v = -nu, 0, nu", xlabel="q", ylabel="a")
    ax[1].legend(fontsize=8)
    x0 = torch.tensor([[0.8, 0.5], [-0.6, 0.9], [0.3, -0.9]])
    t = np.arange(args.eval_horizon + 1)
    for i, c in enumerate(("C0", "C1", "C2")):
        xf = rollout_mean_policy(mean_policy(full), x0[i : i + 1], 2, args.eval_horizon, args.state_bound)
        xq = rollout_mean_policy(mean_policy(qonly), x0[i : i + 1], 1, args.eval_horizon, args.state_bound)
        ax[2].plot(t, xf[:, 0, 0].numpy(), c, lw=2, label="full" if i == 0 else None)
        ax[2].plot(t, xq[:, 0, 0].numpy(), c, ls="--", label="q-only" if i == 0 else None)
    ax[2].set(title="q_t from three initial states", xlabel="t", ylabel="q")
    ax[2].legend(fontsize=8)
    bins = res["q_only"]["residual_bins"]
    ax[3].plot([b["q"] for b in bins], [b["measured_sq_error"] for b in bins], "C3o-", label="measured E[(mu-a*)^2|q]")
    ax[3].plot([b["q"] for b in bins], [b["predicted_4var"] for b in bins], "k--", label="4 Var(v|q)")
    ax[3].set(title="q-only residual on its visited states", xlabel="q")
    ax[3].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out_dir, f"double_integrator_s{args.seed}.png"), dpi=110)
    plt.close(fig)


def chain_run(args: Args, d: int, k: int, seed: int) -> dict:
    t0 = time.time()
    agent = train(args, d, k, seed, make_writer(args, f"chain_d{d}_k{k}_s{seed}"))
    ev = evaluate(args, mean_policy(agent), d, k)
    ev.update(
        order=d, obs_order=k, seed=seed, wall_s=time.time() - t0, stabilizes=stabilizes(ev["stabilized_fraction"])
    )
    return ev


def chain_table_lines(rows, orders) -> list:
    """The chain table (markdown) from chain_run rows: per (d, k) the seeds that stabilize (>= 90 % of the bank),
    the stabilized fraction's mean and population std over seeds, the mean final |q|."""
    lines = [
        "| d | k (observed orders) | seeds stabilizing (>= 90% of the bank) | stabilized fraction, mean ± std |"
        " final abs q, mean |",
        "|---|---|---|---|---|",
    ]
    for d in orders:
        for k in range(1, d + 1):
            rs = [r for r in rows if r["order"] == d and r["obs_order"] == k]
            fr = np.array([r["stabilized_fraction"] for r in rs])
            lines.append(
                f"| {d} | {k}{' (full)' if k == d else ''} | {sum(r['stabilizes'] for r in rs)}/{len(rs)} | "
                f"{fr.mean():.3f} ± {fr.std():.3f} | {np.mean([r['final_abs_q'] for r in rs]):.3g} |"
            )
    return lines


def table_mode(args: Args) -> dict:
    rows = []
    for d in args.orders:
        for k in range(1, d + 1):
            for seed in args.seeds:
                r = chain_run(args, d, k, seed)
                rows.append(r)
                print(
                    f"d={d} k={k} seed={seed}: stabilized {r['stabilized_fraction']:.3f}, final |q| "
                    f"{r['final_abs_q']:.3g} ({r['wall_s']:.0f} s)",
                    flush=True,
                )
    lines = chain_table_lines(rows, args.orders)
    with open(os.path.join(args.out_dir, "chain_table.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return dict(config=recorded_config(args), rows=rows)


def record_files(args: Args) -> Tuple[str, ...]:
    """What a mode writes into --out-dir besides TensorBoard's tb/: its JSON record, and its figure or table."""
    beside = {"pair": f"double_integrator_s{args.seed}.png", "table": "chain_table.md"}.get(args.mode)
    return (record_name(args),) + ((beside,) if beside else ())


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    args = replace(args, out_dir=real_path(args.out_dir))  # one form of the folder, for every check and write
    try:
        validate(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.torch_threads or os.cpu_count() or 1)
    os.makedirs(args.out_dir, exist_ok=True)
    if args.mode == "pair":
        res = pair_mode(args)
        f, q = res["full"], res["q_only"]
        print(f"J* = {res['J_star_analytic']:.4f} (bank, optimal policy: {res['optimal']['discounted_return']:.4f})")
        print(
            f"full obs: return {f['discounted_return']:.4f}, stabilized {f['stabilized_fraction']:.3f}, "
            f"grid RMSE vs a* {f['grid_rmse_vs_a_star']:.4f}"
        )
        print(
            f"q only:   return {q['discounted_return']:.4f}, stabilized {q['stabilized_fraction']:.3f}, "
            f"residual measured/predicted {q['residual_measured_over_predicted']:.3f}"
        )
        for c in res["gradient_check"]:
            print(
                f"gradient at q={c['q']}, v={c['v']}, mu={c['mu']}: MC {c['mc_gradient']:.4f} vs 2(a*-mu) "
                f"{c['predicted']:.4f}"
            )
    elif args.mode == "chain":
        k = args.obs_order or args.order
        res = chain_run(args, args.order, k, args.seed)
        print(json.dumps(res))
    else:
        res = table_mode(args)
    name = record_name(args)
    with open(os.path.join(args.out_dir, name), "w") as fh:
        json.dump(res, fh, indent=2)
    print(f"wrote {os.path.join(args.out_dir, name)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
