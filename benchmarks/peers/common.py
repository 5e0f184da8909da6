"""What the peer scripts share (docs/peers.md): the CPU preset's settings of a task, the command-line checks, and the
run records: eval.jsonl (eq. 7 on the selection bank at ppo_stabilize.py's cadence) and summary.json (its reported
statistics, the same checkpoints on the held-out test bank, speed, library version, provenance). The algorithms
themselves are each script's own, CleanRL style: rsl_rl_ppo.py and sb3_ppo.py."""

import json
import os
import re
import time
from dataclasses import dataclass
from typing import Callable, List, Optional

import numpy as np

import ppo_stabilize as ps
import stabilize_envs
from ppo_stabilize import Activation, FrankaTarget, ObsMode, TaskName
from stabilize_utils.cli import ConfigError, committed_record_reason, real_path, unwritable_reason
from stabilize_utils.provenance import provenance
from stabilize_utils.statistics import meets_rule, run_statistics

RECORDS = ("eval.jsonl", "summary.json")  # what a peer run writes into its --out-dir
EQ7_KEYS = ("success_rate", "dwell", "occupancy")
# ppo_stabilize's fixed PPO settings (Tables 5-6; its Args defaults), the same for every task and preset
FIXED_PPO = dict(gamma=0.99, gae_lambda=0.95, clip_param=0.2, epochs=5, minibatches=4, value_loss_coef=1.0,
                 max_grad_norm=1.0)  # fmt: skip


@dataclass
class PeerArgs:
    """The flags both peer scripts share (each script's Args adds its library's own)."""

    task: TaskName = "cartpole"
    """task (ppo_stabilize.TASKS: Tables 1 and 4), trained as its gymnasium id ZerothOrder/<Task>-v0"""
    beta: float = 0.0
    """velocity-penalty weight beta in r = r0 - beta * min(e_v, c) (Table 1, eq. 3); >= 0"""
    velocity_cap: Optional[float] = None
    """cap c of the velocity error (eq. 3); None: no cap"""
    obs: ObsMode = "full"
    """policy observation: 'full' or 'no-velocity'"""
    franka_target: Optional[FrankaTarget] = None
    """franka only: 'full' (joint error; the default) or 'partial' (hand orientation) reward (Fig. 6)"""
    num_envs: Optional[int] = None
    """parallel environments (None: the CPU preset's 128)"""
    checkpoint_interval: Optional[int] = None
    """evaluation every this many iterations, from iteration 0, and at the last (None: the preset's: 10; humanoid 20)"""
    eval_bank_size: Optional[int] = None
    """starts in each eq. 7 bank (None: the task's, 128; humanoid 640)"""
    activation: Optional[Activation] = None
    """hidden activation (None: the preset's, elu)"""
    overwrite: bool = False
    """replace the records of an earlier run in --out-dir"""
    torch_threads: Optional[int] = None
    """torch intra-op threads (None: all cores)"""
    sim_threads: Optional[int] = None
    """threads of the MuJoCo step (None: all cores)"""


def cpu_preset(task: str) -> dict:
    """ppo_stabilize.py's CPU preset of a task: CPU_PRESET with the task row's cpu_preset overrides, and the fixed
    PPO settings (gamma, lambda, clip, epochs, minibatches, value-loss coefficient, gradient clip)."""
    return {**ps.CPU_PRESET, **ps.TASKS[task].cpu_preset, **FIXED_PPO}


def resolve(args, overrides: dict) -> dict:
    """The run's settings: every field of `overrides` (the Args fields that default to None: the preset's value)
    that is None takes the task's CPU-preset value. ConfigError for values out of range."""
    cfg = cpu_preset(args.task)
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    cfg.update(task=args.task, beta=args.beta, velocity_cap=args.velocity_cap, obs=args.obs, seed=args.seed)
    if args.task == "franka":
        cfg["franka_target"] = args.franka_target or "full"
    elif args.franka_target is not None:
        raise ConfigError(f"--franka-target is only for --task franka, not {args.task}")
    positive = ("num_envs", "num_steps", "iterations", "checkpoint_interval")
    for key in positive:
        if not (isinstance(cfg[key], int) and cfg[key] >= 1):
            raise ConfigError(f"--{key.replace('_', '-')} must be an integer >= 1, got {cfg[key]}")
    if cfg.get("eval_bank_size") is not None and cfg["eval_bank_size"] < 1:
        raise ConfigError(f"--eval-bank-size must be >= 1, got {cfg['eval_bank_size']}")
    if not (np.isfinite(args.beta) and args.beta >= 0):
        raise ConfigError(f"--beta must be a finite number >= 0, got {args.beta}")
    if args.velocity_cap is not None and not (np.isfinite(args.velocity_cap) and args.velocity_cap > 0):
        raise ConfigError(f"--velocity-cap must be > 0 (or None: no cap), got {args.velocity_cap}")
    if cfg["num_envs"] * cfg["num_steps"] < cfg["minibatches"]:
        raise ConfigError(f"--num-envs x --num-steps must be at least {cfg['minibatches']} (the minibatches)")
    for key in ("learning_rate", "init_std"):
        if key in cfg and not (cfg[key] > 0):
            raise ConfigError(f"--{key.replace('_', '-')} must be > 0, got {cfg[key]}")
    if any(h < 1 for h in cfg["hidden"]):
        raise ConfigError(f"--hidden widths must be >= 1, got {' '.join(map(str, cfg['hidden']))}")
    return cfg


def run_name(cfg: dict) -> str:
    """The default run folder name: task, beta, cap, obs, seed (as ppo_stabilize's names, without the hash)."""
    cap = "none" if cfg["velocity_cap"] is None else f"{cfg['velocity_cap']:g}"
    return f"{cfg['task']}__beta{cfg['beta']:g}__cap{cap}__{cfg['obs']}__s{cfg['seed']}"


def out_dir_for(lib: str, out_dir: Optional[str], cfg: dict, overwrite: bool) -> str:
    """--out-dir (default runs/peers/<lib>/<run>, under the working folder's runs/), checked before anything is
    written: writable, not holding a run's records unless --overwrite."""
    path = real_path(out_dir or os.path.join("runs", "peers", lib, run_name(cfg)))
    reason = unwritable_reason(path) or committed_record_reason(path, RECORDS, overwrite)
    if reason is None and not overwrite and any(os.path.lexists(os.path.join(path, n)) for n in RECORDS):
        reason = "it already holds a run's eval.jsonl / summary.json; give --overwrite or another --out-dir"
    if reason is not None:
        raise ConfigError(f"--out-dir {path}: {reason}")
    return path


def eval_iterations(iterations: int, interval: int) -> List[int]:
    """The iterations ppo_stabilize.py evaluates (and checkpoints) at: every `interval` from 0, and the last."""
    return sorted({*range(0, iterations, interval), iterations - 1})


def chunks(iterations: int, interval: int) -> List[tuple]:
    """(first, last) iteration of each training stretch that ends at an evaluation: (0, 0), (1, interval), ..."""
    out, first = [], 0
    for it in eval_iterations(iterations, interval):
        out.append((first, it))
        first = it + 1
    return out


class Records:
    """eval.jsonl, one line per evaluation (eq. 7 on the selection bank), and summary.json at the end. score(policy,
    bank) scores a policy snapshot (a callable for stabilize_envs.score_policy)."""

    def __init__(self, out_dir: str, cfg: dict, library: str, version: str, command: List[str]):
        self.out_dir, self.cfg, self.library, self.version, self.command = out_dir, cfg, library, version, command
        os.makedirs(out_dir, exist_ok=True)
        for name in RECORDS:  # --overwrite: a fresh run
            if os.path.exists(os.path.join(out_dir, name)):
                os.remove(os.path.join(out_dir, name))
        with open(os.path.join(out_dir, "config.json"), "w") as f:
            json.dump({**cfg, "library": library, "library_version": version}, f, indent=2)
        self.evaluations: List[dict] = []
        self.snapshots = {}  # iteration -> policy snapshot, for the test bank at the end
        self.train_s = 0.0  # wall seconds inside the library's training calls (rollouts + updates, no evaluation)
        self.start = time.time()

    def score(self, policy: Callable, bank: str, sim_threads: Optional[int] = None, numpy: Optional[bool] = None):
        cfg = self.cfg
        return stabilize_envs.score_policy(
            policy,
            cfg["task"],
            bank=bank,
            obs=cfg["obs"],
            franka_target=cfg.get("franka_target"),
            bank_size=cfg.get("eval_bank_size"),
            action_clip=cfg.get("action_clip"),
            numpy=numpy,
            sim_threads=sim_threads,
        )

    def evaluate(self, iteration: int, policy: Callable, sim_threads=None, numpy=None) -> dict:
        """eq. 7 of the snapshot `policy` after `iteration` on the selection bank, appended to eval.jsonl."""
        metrics = self.score(policy, "selection", sim_threads, numpy)
        env_steps = (iteration + 1) * self.cfg["num_envs"] * self.cfg["num_steps"]
        row = dict(iteration=iteration, env_steps=env_steps, **{k: metrics[k] for k in EQ7_KEYS})
        row.update({k: v for k, v in metrics.items() if k not in row}, wall_s=round(time.time() - self.start, 2))
        row.update(train_s=round(self.train_s, 3))  # training seconds up to this evaluation (steps/s between them)
        self.evaluations.append(row)
        self.snapshots[iteration] = (policy, numpy)
        with open(os.path.join(self.out_dir, "eval.jsonl"), "a") as f:
            f.write(json.dumps(row) + "\n")
        return row

    def finish(self, sim_threads=None, extra: Optional[dict] = None) -> dict:
        """summary.json: run_statistics of the evaluations, the checkpoints they name scored on the test bank
        (nothing is selected on it), steps per second, library, version, provenance."""
        stats = run_statistics(self.evaluations)
        cfg = self.cfg
        env_steps = cfg["iterations"] * cfg["num_envs"] * cfg["num_steps"]
        summary = {k: cfg.get(k) for k in ("task", "beta", "velocity_cap", "obs", "seed", "iterations")}
        summary.update(library=self.library, library_version=self.version, env_steps=env_steps)
        summary.update(wall_s=round(time.time() - self.start, 2), train_s=round(self.train_s, 2))
        summary.update(steps_per_second=round(env_steps / max(self.train_s, 1e-9)))
        summary.update(stats, rule_met=meets_rule(stats["paper_cadence_best"]))
        tested = {}
        for key in ("paper_cadence_best", "final", "best_all"):
            iteration = stats[key]["iteration"]
            if iteration not in tested:
                policy, numpy = self.snapshots[iteration]
                metrics = self.score(policy, "test", sim_threads, numpy)
                tested[iteration] = dict(iteration=iteration, **{k: metrics[k] for k in EQ7_KEYS})
            summary[f"{key}_test"] = tested[iteration]
        summary.update(extra or {}, provenance=provenance(self.command), config=cfg)
        tmp = os.path.join(self.out_dir, ".summary.json.tmp")
        with open(tmp, "w") as f:
            json.dump(summary, f, indent=2)
        os.replace(tmp, os.path.join(self.out_dir, "summary.json"))
        return summary


def print_summary(summary: dict, out_dir: str):
    def line(e):
        return f"success {e['success_rate']:.3f}, dwell {e['dwell']:.2f} s, occupancy {e['occupancy']:.3f}"

    best, test = summary["paper_cadence_best"], summary["paper_cadence_best_test"]
    print(f"{summary['library']} {summary['library_version']}: {summary['task']} beta={summary['beta']:g}, "
          f"{summary['env_steps']} env steps at {summary['steps_per_second']} steps/s")  # fmt: skip
    print(f"  paper-cadence best (iteration {best['iteration']}): {line(best)}; test bank: {line(test)}")
    print(f"  final: {line(summary['final'])}; rule met: {summary['rule_met']}")
    print(f"  records: {out_dir}")


def error_line(exc: BaseException) -> str:
    """An exception as one line."""
    return re.sub(r"\s+", " ", str(exc)).strip() or type(exc).__name__
