"""Evaluate one checkpoint of a ppo_stabilize.py run with Gaussian action noise added to the policy mean
(a = mu + scale * std * N(0, 1), std the policy's learned std), on the run's own selection bank and metrics (eq. 7).
scale 0 is the paper's deterministic evaluation; scale 1 is the training (stochastic) policy.

  python analysis/humanoid_noise_probe.py --run runs/<humanoid run> --iteration 240

Writes results/humanoid/noise_probe_<run name>_it<iteration>.json (one record per scale) and prints a table.
"""

import json
import os
from dataclasses import dataclass
from typing import Optional, Tuple

import torch
import tyro

import ppo_stabilize as ps
from stabilize_utils.cli import refuse
from stabilize_utils.run_folder import latest_checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository (this file is in analysis/)


@dataclass
class Args:
    run: str
    """run folder of ppo_stabilize.py"""
    iteration: Optional[int] = None
    """checkpoint iteration (None: the latest checkpoint)"""
    scales: Tuple[float, ...] = (0.0, 0.25, 0.5, 1.0)
    """noise scales, in units of the policy's learned std"""
    bank_size: Optional[int] = None
    """selection bank size (None: the run's)"""
    seed: int = 0
    """torch seed of the noise"""
    out_dir: str = os.path.join(ROOT, "results", "humanoid")
    """folder of the JSON record"""


class NoisyPolicy(torch.nn.Module):
    def __init__(self, agent: ps.Agent, scale: float):
        super().__init__()
        self.agent, self.scale = agent, scale

    def policy_mean(self, obs):
        mu = self.agent.policy_mean(obs)
        return mu + self.scale * self.agent.std * torch.randn_like(mu)


def main(args: Args):
    with open(os.path.join(args.run, "config.json")) as f:
        cfg = json.load(f)
    path = (
        os.path.join(args.run, "checkpoints", f"model_{args.iteration}.pt")
        if args.iteration is not None
        else latest_checkpoint(args.run)
    )
    if path is None or not os.path.isfile(path):
        refuse(f"no checkpoint {path!r} in {args.run}")
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    task = ps.task_of(cfg)
    size = args.bank_size or cfg["eval_bank_size"]
    env, agent = ps.env_for(cfg, size, sim_threads=1), ps.agent_from_checkpoint(ckpt, cfg)
    records = []
    for scale in args.scales:
        torch.manual_seed(args.seed)
        metrics = ps.evaluate(NoisyPolicy(agent, scale), env, ps.start_bank(task, size), "cpu", cfg["action_clip"])
        records.append(dict(scale=scale, **metrics))
        print(
            f"noise {scale:4g} x std: success {metrics['success_rate']:.3f}  dwell {metrics['dwell']:.2f} s  "
            f"fell {metrics.get('fell', 0)}/{size}  mean r0 {metrics['mean_r0']:.2f}",
            flush=True,
        )
    env.close()
    out = os.path.join(
        args.out_dir, f"noise_probe_{os.path.basename(os.path.normpath(args.run))}_it{ckpt['iteration']}.json"
    )
    with open(out, "w") as f:
        json.dump(
            dict(
                run=args.run,
                checkpoint=path,
                iteration=ckpt["iteration"],
                bank_size=size,
                mean_std=float(agent.std.detach().mean()),
                records=records,
            ),
            f,
            indent=1,
        )
    print(out)


if __name__ == "__main__":
    main(tyro.cli(Args))
