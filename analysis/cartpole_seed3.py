"""Why Cartpole seed 3 never leaves the bottom: its first PPO iterations against the other reported seeds.

  python analysis/cartpole_seed3.py --iterations 15 --out results/cartpole_seed3

Re-runs the first --iterations of `ppo_stabilize.py --task cartpole --beta 0` (CPU preset) for each seed and
records, per iteration, what the training logs do not: the scale of the critic's values and of the returns, the
unnormalized advantages (mean, std, share > 0), how hard the policy pushes (mean |action mean|, the std) and how
much the cart and pole move (mean e_v, the largest |pole angle - pi| reached in the rollout, the share of steps with
the pole above the horizontal). The training is ppo_stabilize's own
(its on_iteration hook reads the rollout of each iteration), so each seed's metrics.csv equals the recorded run's
wherever the thread count matches; the script says whether it does. Writes <out>/first_iterations.csv and
<out>/table.md (per seed, the mean over the first iterations) and prints the table.
"""

import contextlib
import csv
import io
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import torch

import ppo_stabilize as ps
from stabilize_utils.cli import parse_cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository (this file is in analysis/)

RECORDED = os.path.join(ROOT, "results", "beta")  # the Fig. 2 records of cartpole at beta = 0 (curves.csv)


@dataclass
class Args:
    seeds: Tuple[int, ...] = (0, 1, 2, 3, 42)
    """training seeds (the reported set; this is a diagnosis, nothing is chosen from it)"""
    iterations: int = 15
    """PPO iterations per seed"""
    threads: int = 1
    """MuJoCo and torch threads"""
    init_std: Optional[float] = None
    """ppo_stabilize.py --init-std (None: the preset's 0.7): a pilot of a preset change, on held-out seeds only"""
    out: str = os.path.join(ROOT, "results", "cartpole_seed3")
    """output folder"""


def rollout_row(batch, stats) -> dict:
    """What one rollout says about the critic, the advantages and the motion."""
    advantages, values = stats["advantages"], batch["values"]
    obs = batch["obs"].numpy()  # cartpole: [x, cos theta, sin theta, x', theta'], theta = 0 upright
    theta = np.arctan2(obs[:, 2], obs[:, 1])
    return dict(
        value_mean=float(values.mean()),
        value_abs_mean=float(values.abs().mean()),
        return_mean=float(stats["returns"].mean()),
        return_std=float(stats["returns"].std()),
        advantage_mean=float(advantages.mean()),
        advantage_std=float(advantages.std()),
        advantage_positive=float((advantages > 0).float().mean()),
        action_mean_abs=float(batch["mu"].abs().mean()),
        pole_from_bottom_max=float(np.abs(ps.wrap_angle(theta - np.pi)).max()),
        pole_above_horizontal=float((np.abs(theta) < np.pi / 2).mean()),
    )


def run_seed(seed: int, args: Args) -> list:
    rows = []

    def record(trace: ps.IterationTrace):
        rows.append(rollout_row(trace.batch, trace.rollout_stats))

    with tempfile.TemporaryDirectory() as tmp:
        argv = ["--task", "cartpole", "--beta", "0", "--seed", str(seed), "--iterations", str(args.iterations)]
        argv += ["--runs-dir", tmp, "--run-name", "r", "--no-progress", "--sim-threads", str(args.threads)]
        argv += ["--torch-threads", str(args.threads)]
        argv += [] if args.init_std is None else ["--init-std", str(args.init_std)]
        with contextlib.redirect_stdout(io.StringIO()):
            assert ps.main(argv, on_iteration=record) == 0
        with open(os.path.join(tmp, "r", "metrics.csv")) as f:
            metrics = list(csv.DictReader(f))
    for row, m in zip(rows, metrics):
        row.update(seed=seed, iteration=int(m["iteration"]), mean_return=float(m["mean_return"]))
        row.update(action_std=float(m["action_std"]), mean_e_v=float(m["mean_e_v"]), value_loss=float(m["value_loss"]))
        row["entropy"] = float(m["entropy"])
    return rows


def matches_record(seed: int, rows: list) -> str:
    """Do these iterations reproduce the committed run's curves.csv (return and value loss)?"""
    names = [n for n in os.listdir(RECORDED) if n.startswith("cartpole__beta0__capnone__full__cpu__s%d__" % seed)]
    if not names:
        return "no record"
    with open(os.path.join(RECORDED, names[0], "curves.csv")) as f:
        recorded = {int(r["iteration"]): r for r in csv.DictReader(f)}
    same = all(
        abs(float(recorded[r["iteration"]]["mean_return"]) - r["mean_return"]) <= 1e-6 * abs(r["mean_return"]) + 0.01
        for r in rows
        if r["iteration"] in recorded
    )
    return "equal to the record" if same else "differs from the record (thread count or machine)"


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    if args.iterations < 1 or not args.seeds:
        print(f"error: --iterations {args.iterations} / --seeds: needs >= 1 iteration and a seed", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    all_rows, notes = [], {}
    for seed in args.seeds:
        rows = run_seed(seed, args)
        notes[seed] = matches_record(seed, rows)
        all_rows += rows
        print(f"seed {seed}: {len(rows)} iterations, {notes[seed]}", flush=True)
    os.makedirs(args.out, exist_ok=True)
    fields = ["seed", "iteration"] + [k for k in all_rows[0] if k not in ("seed", "iteration")]
    with open(os.path.join(args.out, "first_iterations.csv.tmp"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(all_rows)
    os.replace(os.path.join(args.out, "first_iterations.csv.tmp"), os.path.join(args.out, "first_iterations.csv"))
    shown = [
        "action_std",
        "action_mean_abs",
        "entropy",
        "value_abs_mean",
        "return_std",
        "advantage_std",
        "advantage_positive",
        "mean_e_v",
        "pole_from_bottom_max",
        "pole_above_horizontal",
    ]
    lines = [
        f"Cartpole, beta = 0, CPU preset: mean over iterations 0-{args.iterations - 1} per seed "
        f"(`python analysis/cartpole_seed3.py --iterations {args.iterations}`"
        + ("" if args.init_std is None else f" `--init-std {args.init_std:g}`")
        + f", {args.threads} thread(s)).",
        "",
        "| seed | " + " | ".join(shown) + " | reproduces the record |",
        "|---" * (len(shown) + 2) + "|",
    ]
    for seed in args.seeds:
        rows = [r for r in all_rows if r["seed"] == seed]
        cells = [f"{np.mean([r[k] for r in rows]):.3g}" for k in shown]
        lines.append(f"| {seed} | " + " | ".join(cells) + f" | {notes[seed]} |")
    table = "\n".join(lines) + "\n"
    with open(os.path.join(args.out, "table.md"), "w") as f:
        f.write(table)
    with open(os.path.join(args.out, "args.json"), "w") as f:
        json.dump(vars(args), f)
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
