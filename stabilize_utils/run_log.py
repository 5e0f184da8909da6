"""A training run's logs: metrics.csv (one row per iteration), eval.jsonl and its checkpoints, TensorBoard scalars,
and the progress bar."""

import csv
import json
import math
import os
from typing import List, Optional

import numpy as np

from stabilize_utils.run_folder import atomic_torch_save, atomic_write_json, set_aside_summary


class RunLog:
    """A run's logs: metrics.csv (one row per iteration), eval.jsonl and its checkpoints, TensorBoard scalars, and
    the progress bar (docs/ppo_stabilize.md, Logged metrics)."""

    def __init__(self, run_dir: str, cfg: dict, fields: List[str], resumed_at: Optional[int], progress: bool):
        from torch.utils.tensorboard import SummaryWriter

        self.run_dir, self.fields, self.trained_on = run_dir, fields, False
        atomic_write_json(dict(cfg), os.path.join(run_dir, "config.json"))
        self.writer = SummaryWriter(run_dir, purge_step=None if resumed_at is None else resumed_at + 1)
        if resumed_at is None:
            self.writer.add_text("config", "|key|value|\n|-|-|\n" + "\n".join(f"|{k}|{v}|" for k, v in cfg.items()))
        path = os.path.join(run_dir, "metrics.csv")
        new_csv = not os.path.exists(path)
        self.metrics_file = open(path, "a", newline="")
        self.metrics_csv = csv.DictWriter(self.metrics_file, fieldnames=fields, lineterminator="\n")
        if new_csv:
            self.metrics_csv.writeheader()
        self.bar = None
        if progress:
            from tqdm import tqdm

            start = 0 if resumed_at is None else resumed_at + 1
            self.bar = tqdm(total=cfg["iterations"], initial=start, desc=cfg["task"], dynamic_ncols=True)

    def log_iteration(self, row: dict, physics_ms_per_step: float):
        """One metrics.csv row and the iteration's TensorBoard scalars."""
        it, writer = row["iteration"], self.writer
        if not self.trained_on:  # the first new iteration: a finished run that trains on is no longer finished
            set_aside_summary(self.run_dir)
            self.trained_on = True
        self.metrics_csv.writerow({k: row[k] for k in self.fields})
        self.metrics_file.flush()
        for key in ("mean_return", "mean_episode_r0", "mean_r0", "mean_e_v"):
            if math.isfinite(row[key]):
                writer.add_scalar(f"train/{key}", row[key], it)
        for key in ("policy_loss", "value_loss", "entropy", "kl", "clip_fraction"):
            writer.add_scalar(f"loss/{key}", row[key], it)
        writer.add_scalar("train/learning_rate", row["learning_rate"], it)
        writer.add_scalar("train/action_std", row["action_std"], it)
        writer.add_scalar("perf/sps", row["sps"], it)
        writer.add_scalar("perf/physics_ms_per_step", physics_ms_per_step, it)  # inside the MuJoCo calls
        writer.add_scalar("perf/diverged_total", row["diverged_total"], it)

    def log_checkpoint(self, state: dict, evaluation: Optional[dict], is_best: bool):
        """A checkpoint; at an evaluation also its scalars and eval.jsonl line, and best.pt when it is the best."""
        it = state["iteration"]
        if evaluation is not None:
            for key in ("success_rate", "dwell", "occupancy", "mean_r0", "mean_e_v"):
                self.writer.add_scalar(f"eval/{key}", evaluation[key], it)
            with open(os.path.join(self.run_dir, "eval.jsonl"), "a") as f:
                f.write(json.dumps(evaluation) + "\n")
        atomic_torch_save(state, os.path.join(self.run_dir, "checkpoints", f"model_{it}.pt"))
        if is_best:
            atomic_torch_save(state, os.path.join(self.run_dir, "checkpoints", "best.pt"))

    def show_progress(self, row: dict, loop):
        if self.bar is not None:
            post = dict(sps=row["sps"], ret=f"{np.mean(loop.returns_window):.1f}" if loop.returns_window else "-")
            if loop.last_eval is not None:
                post.update(dwell=f"{loop.last_eval['dwell']:.2f}s", succ=f"{loop.last_eval['success_rate']:.2f}")
            self.bar.set_postfix(post)
            self.bar.update(1)

    def close(self):
        if self.bar is not None:
            self.bar.close()
        self.metrics_file.close()
        self.writer.close()
