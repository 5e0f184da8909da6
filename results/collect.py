"""Collect ppo_stabilize.py run summaries into a committed results folder and a mean ± std table.

  python results/collect.py --runs-dir runs --out results/planar_beta0 --beta 0 --obs full --preset cpu
  python results/collect.py --runs-dir runs results/no-velocity --name-prefix cartpole__ cartpole_damp10__ \
      --seeds 0 1 2 --obs any --out results/physics/cart_damping          # issue 18: damped vs undamped cartpole

Copies each matching runs/<name>/summary.json (plus its eval.jsonl and metrics.csv: small text files) to
<out>/<name>/, then writes <out>/table.md and <out>/table.json: per condition (the task, with its --speed-limit /
--cart-damping variant and, with --obs any, the observation), the seeds found, Success Rate and Dwell of the final
and of the best evaluation (mean ± population std over seeds, as the paper's figures), and wall-clock.
"""

import json
import os
import shutil
import sys
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import tyro

# paper values at beta = 0, full observation (Section 5, "Velocity rewards are not required")
PAPER_BETA0 = {
    "acrobot": (1.00, 8.13),
    "pendubot": (0.973, 7.00),
    "cartpole": (1.00, 7.81),
    "double_cartpole": (1.00, 8.88),
    "quadcopter": (0.894, 10.09),
    "franka": (0.870, 14.86),
    "humanoid": (0.997, 6.74),
}


@dataclass
class Args:
    runs_dir: Tuple[str, ...] = ("runs",)
    """folders holding run folders (ppo_stabilize.py's, or committed records with a summary.json each)"""
    name_prefix: Tuple[str, ...] = ()
    """keep runs whose folder name starts with one of these strings (none: every name)"""
    seeds: Optional[Tuple[int, ...]] = None
    """keep runs with these seeds (None: every seed)"""
    out: str = "results/planar_beta0"
    """results folder to write"""
    beta: Optional[float] = 0.0
    """keep runs with this beta (None: every beta, each its own row)"""
    obs: str = "full"
    """keep runs with this observation mode ('any': every mode, each its own row)"""
    preset: str = "cpu"
    """keep runs with this preset"""
    velocity_cap: Optional[float] = None
    """keep runs with this cap"""
    any_cap: bool = False
    """keep runs with any cap, each cap its own row"""


def mean_std(values):
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std())  # population std, as the paper's bands


def condition(summary: dict, config: dict, args: Args) -> str:
    """The table row of a run: its task and physics variant, plus its observation and cap where those vary."""
    label = summary["task"]
    if config.get("speed_limit") is not None:
        label += f"_vmax{config['speed_limit']:g}"
    if config.get("cart_damping") is not None:
        label += f"_damp{config['cart_damping']:g}"
    if args.beta is None:
        label += f" β={summary['beta']:g}"
    if args.obs == "any":
        label += f" ({summary['obs']})"
    if args.any_cap:
        label += f" (cap {'none' if summary['velocity_cap'] is None else format(summary['velocity_cap'], 'g')})"
    return label


def main(args: Args):
    for folder in args.runs_dir:
        if not os.path.isdir(folder):
            print(f"error: --runs-dir {folder} is not a folder", file=sys.stderr)
            sys.exit(2)
    by_task = {}
    for folder in args.runs_dir:
        for name in sorted(os.listdir(folder)):
            path = os.path.join(folder, name, "summary.json")
            if not os.path.exists(path) or (args.name_prefix and not name.startswith(args.name_prefix)):
                continue
            with open(path) as f:
                s = json.load(f)
            config_path = os.path.join(folder, name, "config.json")
            config = {}
            if os.path.exists(config_path):
                with open(config_path) as f:
                    text = f.read()
                config = json.loads(text) if text.strip() else {}
            if (
                s["preset"] != args.preset
                or args.beta not in (None, s["beta"])
                or args.obs not in ("any", s["obs"])
                or not (args.any_cap or s["velocity_cap"] == args.velocity_cap)
                or (args.seeds is not None and s["seed"] not in args.seeds)
            ):
                continue
            dest = os.path.join(args.out, name)
            if os.path.abspath(dest) != os.path.abspath(os.path.join(folder, name)):
                os.makedirs(dest, exist_ok=True)
                for file in ("summary.json", "eval.jsonl", "metrics.csv", "config.json", "curves.csv"):
                    if os.path.exists(os.path.join(folder, name, file)):
                        shutil.copy(os.path.join(folder, name, file), os.path.join(dest, file))
            by_task.setdefault(condition(s, config, args), []).append(s)
    table, lines = (
        {},
        [
            "| task | seeds | env steps | wall-clock per run | final success | final dwell (s) | "
            "best success | best dwell (s) | paper success | paper dwell (s) |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ],
    )
    for task, runs in by_task.items():
        row = dict(
            seeds=sorted(r["seed"] for r in runs),
            env_steps=runs[0]["env_steps"],
            wall_s=mean_std([r["wall_s"] for r in runs]),
            machine=runs[0]["machine"],
        )
        for which in ("final", "best"):
            row[f"{which}_success"] = mean_std([r[which]["success_rate"] for r in runs])
            row[f"{which}_dwell"] = mean_std([r[which]["dwell"] for r in runs])
        table[task] = row
        paper = (
            PAPER_BETA0.get(runs[0]["task"], ("-", "-"))
            if runs[0]["obs"] == "full" and runs[0]["beta"] == 0
            else ("-", "-")
        )
        fmt = lambda ms, d=3: f"{ms[0]:.{d}f} ± {ms[1]:.{d}f}"  # noqa: E731
        lines.append(
            f"| {task} | {','.join(map(str, row['seeds']))} | {row['env_steps'] / 1e6:.1f}M | "
            f"{row['wall_s'][0] / 60:.1f} min | {fmt(row['final_success'])} | {fmt(row['final_dwell'], 2)} | "
            f"{fmt(row['best_success'])} | {fmt(row['best_dwell'], 2)} | {paper[0]} | {paper[1]} |"
        )
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "table.json"), "w") as f:
        json.dump(table, f, indent=2)
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main(tyro.cli(Args))
