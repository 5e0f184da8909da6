"""A training run's logs: metrics.csv (one row per iteration), eval.jsonl and its checkpoints, TensorBoard scalars,
and the progress bar."""

import csv
import json
import os
from typing import List, Optional

import numpy as np

from stabilize_utils.run_folder import atomic_torch_save, atomic_write_json, set_aside_summary


class RunLog:
    """A run's logs: metrics.csv (one row per iteration), eval.jsonl and its checkpoints, TensorBoard scalars, and
    the progress bar (docs/ppo_stabilize.md, Logged metrics). What is logged, under which tag, and which checkpoint
    is best are the experiment's (ppo_stabilize.train); this writes what it is given."""

    def __init__(self, run_dir: str, cfg: dict, fields: List[str], resumed_at: Optional[int], progress: bool):
        from torch.utils.tensorboard import SummaryWriter

        self.run_dir, self.fields, self.trained_on = run_dir, fields, False
        os.makedirs(os.path.join(run_dir, "checkpoints"), exist_ok=True)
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

    def log_iteration(self, row: dict, scalars: dict):
        """One metrics.csv row, and TensorBoard scalars {tag: value} at the row's iteration."""
        if not self.trained_on:  # the first new iteration: a finished run that trains on is no longer finished
            set_aside_summary(self.run_dir)
            self.trained_on = True
        self.metrics_csv.writerow({k: row[k] for k in self.fields})
        self.metrics_file.flush()
        self.add_scalars(scalars, row["iteration"])

    def log_evaluation(self, evaluation: dict, scalars: dict):
        """One eval.jsonl line, and TensorBoard scalars {tag: value} at the evaluation's iteration."""
        with open(os.path.join(self.run_dir, "eval.jsonl"), "a") as f:
            f.write(json.dumps(evaluation) + "\n")
        self.add_scalars(scalars, evaluation["iteration"])

    def add_scalars(self, scalars: dict, step: int):
        for tag, value in scalars.items():
            self.writer.add_scalar(tag, value, step)

    def save_checkpoint(self, state: dict, name: str):
        """checkpoints/<name>, written atomically (whole or absent)."""
        atomic_torch_save(state, os.path.join(self.run_dir, "checkpoints", name))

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
