"""Holding measured, not assumed: each double cart long run continued a fixed window of iterations past the one at
which its stopping rule ended it, with no stopping rule, and read over that window alone: the median of the window's
evaluations (selection bank) and of the same checkpoints replayed on the held-out test bank. The stop decides where
the window starts, never the statistic that judges the hold.

  python analysis/hold_window.py run RUN [RUN ...]   # results/long/RUN -> runs/hold_window/RUN, trains the window
  python analysis/hold_window.py save                # every window in runs/hold_window/ -> results/long/hold_window/
  python analysis/hold_window.py report              # results/long/hold_window/table.md from the saved windows

`run` again continues a window that was interrupted (its latest checkpoint), or only replays what is left on the
test bank. A window's run folder is the long run's copy with the stopping rule taken out of its config and the budget
set to the stop + --window iterations; the long run itself (results/long/RUN) is only read.
"""

import glob
import json
import os
import shutil
import sys
from dataclasses import dataclass
from typing import Annotated, Tuple, Union

import torch
import tyro

import ppo_stabilize as ps
from stabilize_utils.cli import ConfigError, parse_cli, real_path
from stabilize_utils.provenance import provenance
from stabilize_utils.run_folder import atomic_write_json, latest_checkpoint, read_evaluations
from stabilize_utils.statistics import median_of_last, meets_rule

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WINDOW = 500  # iterations past the stop
WINDOW_RECORDS = ("config.json", "metrics.csv", "eval.jsonl", "test_bank.jsonl", "window.json")


@dataclass
class Run:
    """Train each run's window (or continue it) and replay its checkpoints on the test bank."""

    runs: tyro.conf.Positional[Tuple[str, ...]]
    """long-run names (folders of --long-dir) whose stopping rule ended them"""
    window: int = WINDOW
    """iterations past the stop"""
    long_dir: str = os.path.join(ROOT, "results", "long")
    """the committed long runs (read only)"""
    runs_dir: str = os.path.join(ROOT, "runs", "hold_window")
    """where the windows train"""
    saved_dir: str = os.path.join(ROOT, "results", "long", "hold_window")
    """saved windows (`save`): a window not in --runs-dir continues from its saved copy there"""


@dataclass
class Save:
    """Copy every window's records and latest checkpoint from --runs-dir to --out-dir (commit it)."""

    runs_dir: str = os.path.join(ROOT, "runs", "hold_window")
    """where the windows train"""
    out_dir: str = os.path.join(ROOT, "results", "long", "hold_window")
    """the committed copies"""


@dataclass
class Report:
    """The window table from the saved windows."""

    out_dir: str = os.path.join(ROOT, "results", "long", "hold_window")
    """the committed copies (table.md is written there)"""


def window_config(cfg: dict, stop: int, window: int) -> dict:
    """The long run's config without its stopping rule, its budget the stop's iteration + 1 + window."""
    out = {k: v for k, v in cfg.items() if k not in ("stop_success", "stop_dwell")}
    out["iterations"] = stop + 1 + window
    return out


def start_window(long_run: str, run_dir: str, window: int, saved: str) -> Tuple[dict, dict]:
    """(window config, checkpoint to continue from): the window's own latest checkpoint when it was interrupted (in
    run_dir, else its saved copy `saved`), or a fresh copy of the long run at its stop."""
    with open(os.path.join(long_run, "summary.json")) as f:
        summary = json.load(f)
    if not summary.get("stop_rule_met"):
        raise ConfigError(f"{long_run}: its stopping rule did not end it (no stop to continue past)")
    stop = summary["last_iteration"]
    if not os.path.isdir(run_dir) and os.path.isdir(saved):  # a window saved part-way, on another machine
        shutil.copytree(saved, run_dir)
    if not os.path.isdir(run_dir):
        shutil.copytree(long_run, run_dir, ignore=shutil.ignore_patterns("summary*.json", "segments.jsonl"))
    with open(os.path.join(long_run, "config.json")) as f:
        cfg = window_config(json.load(f), stop, window)
    ckpt = torch.load(latest_checkpoint(run_dir), map_location="cpu", weights_only=False)
    ckpt["config"], ckpt["path"] = cfg, latest_checkpoint(run_dir)
    atomic_write_json(dict(stop=stop, window=window, first=stop + 1, last=stop + window), f"{run_dir}/window.json")
    return cfg, ckpt


def replay_on_test_bank(cfg: dict, run_dir: str, iterations) -> None:
    """Each window checkpoint on the held-out test bank (eq. 7), appended to test_bank.jsonl (those not there yet)."""
    path = os.path.join(run_dir, "test_bank.jsonl")
    done = {e["iteration"] for e in read_jsonl(path)}
    bank = ps.start_bank(ps.task_of(cfg), cfg["eval_bank_size"], ps.TEST_BANK_SEED)
    env = ps.env_for(cfg, cfg["eval_bank_size"], 1)
    try:
        for it in (i for i in iterations if i not in done):
            ckpt = torch.load(
                os.path.join(run_dir, "checkpoints", f"model_{it}.pt"), map_location="cpu", weights_only=False
            )
            metrics = ps.evaluate(ps.agent_from_checkpoint(ckpt, cfg).eval(), env, bank, "cpu", cfg["action_clip"])
            with open(path, "a") as f:
                f.write(
                    json.dumps(dict(iteration=it, **{k: metrics[k] for k in ("success_rate", "dwell", "occupancy")}))
                )
                f.write("\n")
    finally:
        env.close()


def read_jsonl(path: str) -> list:
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return sorted((json.loads(line) for line in f if line.strip()), key=lambda e: e["iteration"])


def run_window(long_run: str, run_dir: str, window: int, saved: str) -> None:
    cfg, ckpt = start_window(long_run, run_dir, window, saved)
    if ckpt["iteration"] + 1 < cfg["iterations"]:  # the window's training (train() keeps every checkpoint)
        run = ps.Runtime(device="cpu", sim_threads=1, torch_threads=1, progress=False)
        ps.train(run, cfg, run_dir, ckpt, command=["analysis/hold_window.py", "run", os.path.basename(run_dir)])
    with open(os.path.join(run_dir, "window.json")) as f:
        info = json.load(f)
    inside = [e["iteration"] for e in read_evaluations(run_dir) if e["iteration"] >= info["first"]]
    replay_on_test_bank(cfg, run_dir, inside)
    info.update(provenance=provenance(["analysis/hold_window.py", "run", os.path.basename(run_dir)]))
    atomic_write_json(info, os.path.join(run_dir, "window.json"))


def window_statistics(run_dir: str) -> dict:
    """Over the window only: the median of its evaluations, the same of its checkpoints on the test bank, and how
    many of its evaluations meet the rule."""
    with open(os.path.join(run_dir, "window.json")) as f:
        info = json.load(f)
    selection = [e for e in read_evaluations(run_dir) if info["first"] <= e["iteration"] <= info["last"]]
    test = [e for e in read_jsonl(os.path.join(run_dir, "test_bank.jsonl")) if e["iteration"] >= info["first"]]
    return dict(
        stop=info["stop"],
        window=info["window"],
        evaluations=len(selection),
        selection_median=median_of_last(selection, len(selection)),
        test_median=median_of_last(test, len(test)),
        meeting_rule=sum(meets_rule(e) for e in selection),
        complete=bool(selection) and selection[-1]["iteration"] == info["last"] and len(test) == len(selection),
    )


def save(args: Save) -> None:
    for run_dir in sorted(glob.glob(os.path.join(args.runs_dir, "*", "window.json"))):
        run_dir = os.path.dirname(run_dir)
        dest = os.path.join(args.out_dir, os.path.basename(run_dir))
        tmp = dest + ".tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        os.makedirs(os.path.join(tmp, "checkpoints"))
        for name in (n for n in WINDOW_RECORDS if os.path.exists(os.path.join(run_dir, n))):
            shutil.copy2(os.path.join(run_dir, name), os.path.join(tmp, name))
        latest = latest_checkpoint(run_dir)  # to continue an interrupted window on another machine
        shutil.copy2(latest, os.path.join(tmp, "checkpoints", os.path.basename(latest)))
        if os.path.isdir(dest):
            shutil.rmtree(dest)
        os.replace(tmp, dest)
        print(f"saved {dest}")


def report(args: Report) -> None:
    if not glob.glob(os.path.join(args.out_dir, "*", "window.json")):
        raise ConfigError(f"--out-dir {args.out_dir}: no saved window (run `python analysis/hold_window.py save`)")
    rows = ["| run | stop | window evaluations | median success / dwell (selection) | median success / dwell (test) "
            "| evaluations meeting the rule | held |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for run_dir in sorted(glob.glob(os.path.join(args.out_dir, "*", "window.json"))):
        run_dir, s = os.path.dirname(run_dir), window_statistics(os.path.dirname(run_dir))
        sel, test = s["selection_median"], s["test_median"]
        cell = lambda m: "-" if m is None else f"{m['success_rate']:.3f} / {m['dwell']:.2f} s"  # noqa: E731
        held = ("yes" if meets_rule(sel) and meets_rule(test) else "no") if s["complete"] else "window not complete"
        rows.append(
            f"| {os.path.basename(run_dir)} | {s['stop']} | {s['evaluations']} | {cell(sel)} | {cell(test)} | "
            f"{s['meeting_rule']} of {s['evaluations']} | {held} |"
        )
    with open(os.path.join(args.out_dir, "table.md"), "w") as f:
        f.write("\n".join(rows) + "\n")
    print("\n".join(rows))


Cli = Union[
    Annotated[Run, tyro.conf.subcommand("run")],
    Annotated[Save, tyro.conf.subcommand("save")],
    Annotated[Report, tyro.conf.subcommand("report")],
]


def main(argv=None) -> int:
    args = parse_cli(Cli, argv)
    try:
        if isinstance(args, Run):
            for name in args.runs:
                long_run = os.path.join(real_path(args.long_dir), name)
                if not os.path.isfile(os.path.join(long_run, "summary.json")):
                    raise ConfigError(f"{name}: no finished long run in {args.long_dir}")
            for name in args.runs:
                long_run, saved = os.path.join(real_path(args.long_dir), name), os.path.join(args.saved_dir, name)
                run_window(long_run, os.path.join(args.runs_dir, name), args.window, saved)
        elif isinstance(args, Save):
            save(args)
        else:
            report(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
