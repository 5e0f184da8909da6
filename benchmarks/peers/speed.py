"""The three PPO implementations' speed on one task, one after the other on the same machine (docs/peers.md, Speed).

Runs ppo_stabilize.py, benchmarks/peers/rsl_rl_ppo.py and benchmarks/peers/sb3_ppo.py for a few iterations of the
task's CPU preset (128 envs x 600 steps), one torch thread and one physics thread each, and writes speed.json: the
env steps per second of every iteration after the first (ppo_stabilize.py: metrics.csv's `sps`, rollout and update;
a peer: the batch over the difference of successive `train_s` in its eval.jsonl, its training calls only), their
median, the ratio of each peer's median to ppo_stabilize.py's, the machine and the provenance. Compare speeds only
as the ratios of one such run on an otherwise idle machine.

    python benchmarks/peers/speed.py                                   # cartpole, 6 iterations -> runs/peers/speed
    python benchmarks/peers/speed.py --out-dir results/peers/speed --overwrite   # the committed record
"""

import csv
import glob
import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ppo_stabilize import TaskName
from stabilize_utils.cli import ROOT, committed_record_reason, parse_cli, real_path, refuse, unwritable_reason
from stabilize_utils.numerics import machine_description
from stabilize_utils.provenance import provenance
from stabilize_utils.run_folder import atomic_write_json


@dataclass
class Args:
    task: TaskName = "cartpole"
    """task, at its CPU preset's batch"""
    iterations: int = 6
    """PPO iterations of each implementation (the first, which warms up, is left out of the median); >= 2"""
    out_dir: str = "runs/peers/speed"
    """folder of speed.json (the committed record: results/peers/speed, with --overwrite)"""
    overwrite: bool = False
    """replace a committed speed.json"""
    num_envs: Optional[int] = None
    """parallel environments of each implementation (None: the CPU preset's; smaller only for a smoke test)"""
    num_steps: Optional[int] = None
    """rollout steps per environment and iteration (None: the CPU preset's)"""
    eval_bank_size: Optional[int] = None
    """starts of each evaluation (None: the task's)"""


def run(argv, cwd):
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    done = subprocess.run([sys.executable, *argv], cwd=cwd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {done.returncode}: {done.stderr.strip().splitlines()[-1:]}")


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    out, load_before = real_path(args.out_dir), os.getloadavg()[0]  # the machine's load before the benchmark
    if args.iterations < 2:
        return refuse(f"--iterations {args.iterations}: needs 2 or more (the first warms up)")
    for flag, value in (("--num-envs", args.num_envs), ("--num-steps", args.num_steps)):
        if value is not None and value < 1:
            return refuse(f"{flag} {value}: needs 1 or more")
    if (reason := unwritable_reason(out)) or (reason := committed_record_reason(out, ("speed.json",), args.overwrite)):
        return refuse(f"--out-dir {args.out_dir}: {reason}")
    threads = ["--torch-threads", "1", "--sim-threads", "1"]
    its = ["--task", args.task, "--iterations", str(args.iterations)]
    for flag, value in (("--num-envs", args.num_envs), ("--num-steps", args.num_steps)):
        its += [] if value is None else [flag, str(value)]
    its += [] if args.eval_bank_size is None else ["--eval-bank-size", str(args.eval_bank_size)]
    sps = {}
    with tempfile.TemporaryDirectory() as tmp:
        run(["ppo_stabilize.py", *its, *threads, "--runs-dir", tmp, "--no-progress"], ROOT)
        (metrics,) = glob.glob(os.path.join(tmp, "*", "metrics.csv"))
        with open(metrics) as f:
            sps["ppo_stabilize"] = [float(r["sps"]) for r in csv.DictReader(f)][1:]
        for lib in ("rsl_rl", "sb3"):
            folder = os.path.join(tmp, lib)
            script = os.path.join("benchmarks", "peers", f"{lib}_ppo.py")
            run([script, *its, "--checkpoint-interval", "1", *threads, "--out-dir", folder], ROOT)
            with open(os.path.join(folder, "eval.jsonl")) as f:
                evals = [json.loads(line) for line in f if line.strip()]
            batch = evals[1]["env_steps"] - evals[0]["env_steps"]
            train_s = [e["train_s"] for e in evals]
            sps[lib] = [batch / (b - a) for a, b in zip(train_s, train_s[1:])]  # iterations 1, 2, ...
    median = {k: float(np.median(v)) for k, v in sps.items()}
    record = dict(
        task=args.task,
        iterations=args.iterations,
        batch=batch,
        steps_per_second={k: [round(x) for x in v] for k, v in sps.items()},
        median_steps_per_second={k: round(v) for k, v in median.items()},
        ratio_to_ppo_stabilize={k: round(v / median["ppo_stabilize"], 3) for k, v in median.items()},
        threads="one torch thread and one physics thread each, one implementation at a time",
        machine=machine_description(),
        load_before=load_before,
        provenance=provenance(["benchmarks/peers/speed.py", *(sys.argv[1:] if argv is None else argv)]),
    )
    os.makedirs(out, exist_ok=True)
    atomic_write_json(record, os.path.join(out, "speed.json"))
    print(json.dumps(record["median_steps_per_second"]), json.dumps(record["ratio_to_ppo_stabilize"]))
    print(f"wrote {os.path.join(out, 'speed.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
