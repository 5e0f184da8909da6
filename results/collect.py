"""Collect ppo_stabilize.py run summaries into a committed results folder and a mean ± std table.

  python results/collect.py --runs-dir runs --out results/planar_beta0 --beta 0 --obs full --preset cpu

Copies each matching runs/<name>/summary.json (plus its eval.jsonl and metrics.csv: small text files) to
<out>/<name>/, then writes <out>/table.md and <out>/table.json: per task, the seeds found, Success Rate and Dwell of
the final and of the best evaluation (mean ± population std over seeds, as the paper's figures), and wall-clock.
"""
import json
import os
import shutil
import sys
from dataclasses import dataclass
from typing import Optional

import numpy as np
import tyro

# paper values at beta = 0, full observation (Section 5, "Velocity rewards are not required")
PAPER_BETA0 = {"acrobot": (1.00, 8.13), "pendubot": (0.973, 7.00), "cartpole": (1.00, 7.81),
               "double_cartpole": (1.00, 8.88), "quadcopter": (0.894, 10.09), "franka": (0.870, 14.86),
               "humanoid": (0.997, 6.74)}


@dataclass
class Args:
    runs_dir: str = "runs"
    """folder holding run folders"""
    out: str = "results/planar_beta0"
    """results folder to write"""
    beta: float = 0.0
    """keep runs with this beta"""
    obs: str = "full"
    """keep runs with this observation mode"""
    preset: str = "cpu"
    """keep runs with this preset"""
    velocity_cap: Optional[float] = None
    """keep runs with this cap"""


def mean_std(values):
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std())  # population std, as the paper's bands


def main(args: Args):
    if not os.path.isdir(args.runs_dir):
        sys.exit(f"error: --runs-dir {args.runs_dir} is not a folder")
    by_task = {}
    for name in sorted(os.listdir(args.runs_dir)):
        path = os.path.join(args.runs_dir, name, "summary.json")
        if not os.path.exists(path):
            continue
        with open(path) as f:
            s = json.load(f)
        if (s["beta"], s["obs"], s["preset"], s["velocity_cap"]) != (args.beta, args.obs, args.preset,
                                                                      args.velocity_cap):
            continue
        dest = os.path.join(args.out, name)
        os.makedirs(dest, exist_ok=True)
        for file in ("summary.json", "eval.jsonl", "metrics.csv", "config.json"):
            shutil.copy(os.path.join(args.runs_dir, name, file), os.path.join(dest, file))
        by_task.setdefault(s["task"], []).append(s)
    table, lines = {}, ["| task | seeds | env steps | wall-clock per run | final success | final dwell (s) | "
                        "best success | best dwell (s) | paper success | paper dwell (s) |",
                        "|---|---|---|---|---|---|---|---|---|---|"]
    for task, runs in by_task.items():
        row = dict(seeds=sorted(r["seed"] for r in runs), env_steps=runs[0]["env_steps"],
                   wall_s=mean_std([r["wall_s"] for r in runs]), machine=runs[0]["machine"])
        for which in ("final", "best"):
            row[f"{which}_success"] = mean_std([r[which]["success_rate"] for r in runs])
            row[f"{which}_dwell"] = mean_std([r[which]["dwell"] for r in runs])
        table[task] = row
        paper = PAPER_BETA0.get(task, (float("nan"), float("nan")))
        fmt = lambda ms, d=3: f"{ms[0]:.{d}f} ± {ms[1]:.{d}f}"  # noqa: E731
        lines.append(f"| {task} | {','.join(map(str, row['seeds']))} | {row['env_steps'] / 1e6:.1f}M | "
                     f"{row['wall_s'][0] / 60:.1f} min | {fmt(row['final_success'])} | {fmt(row['final_dwell'], 2)} | "
                     f"{fmt(row['best_success'])} | {fmt(row['best_dwell'], 2)} | {paper[0]} | {paper[1]} |")
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "table.json"), "w") as f:
        json.dump(table, f, indent=2)
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
