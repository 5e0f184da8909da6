"""A run folder (<runs-dir>/<run name>/): atomic saves, the lock that keeps one training process per folder, the
checkpoints a resume reads or sets aside, the logs it truncates, the evaluations it reads, and the stop request
that turns SIGINT / SIGTERM into a checkpoint."""

import fcntl
import json
import os
import signal
import threading
import time
from typing import Callable, List, Optional, Tuple

import torch

from stabilize_utils.cli import ConfigError, unwritable_reason


def atomic_torch_save(obj, path: str):
    tmp = f"{path}.tmp{os.getpid()}"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def atomic_write_json(obj, path: str):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
    os.replace(tmp, path)


def other_settings_reason(
    out_dir: str, records: Tuple[str, ...], settings: dict, recorded: Optional[dict]
) -> Optional[str]:
    """Why writing records made with `settings` into `out_dir` would replace records made with other ones (None:
    no such record there, or the same settings). `recorded`: the settings the folder's records were made with, None
    where unknown. Keys only one side has are not compared (fields added since)."""
    present = [n for n in records if os.path.exists(os.path.join(out_dir, n))]
    if not present:
        return None
    if recorded is None:
        return f"it holds {', '.join(present)} made with settings it does not record"
    differing = sorted(k for k in set(settings) & set(recorded) if settings[k] != recorded[k])
    if differing:
        changes = ", ".join(f"{k}: {recorded[k]!r} -> {settings[k]!r}" for k in differing)
        return f"it holds {', '.join(present)} made with other settings ({changes})"
    return None


def latest_checkpoint(run_dir: str) -> Optional[str]:
    ckpt_dir = os.path.join(run_dir, "checkpoints")
    if not os.path.isdir(ckpt_dir):
        return None
    names = [f for f in os.listdir(ckpt_dir) if f.startswith("model_") and f.endswith(".pt")]
    if not names:
        return None
    return os.path.join(ckpt_dir, max(names, key=lambda f: int(f[6:-3])))


def truncate_log(path: str, last_iteration: int, key: str = "iteration"):
    """On resume, drop log rows written after the checkpoint being resumed (they will be produced again)."""
    if not os.path.exists(path):
        return
    with open(path) as f:
        lines = f.readlines()
    if lines and not lines[-1].endswith("\n"):  # a torn last write (disk full, power loss): produced again
        lines = lines[:-1]
    if path.endswith(".csv"):
        header, rows = lines[:1], lines[1:]
        col = header[0].strip().split(",").index(key) if header else 0
        keep = header + [r for r in rows if int(r.split(",")[col]) <= last_iteration]
    else:
        keep = [r for r in lines if json.loads(r)[key] <= last_iteration]
    with open(path + ".tmp", "w") as f:
        f.writelines(keep)
    os.replace(path + ".tmp", path)


def set_aside_later_checkpoints(run_dir: str, ckpt: dict):
    """Resuming from an older checkpoint: move the later ones (an abandoned branch) into a subfolder, never delete
    them, and make best.pt the best of the branch being continued."""
    ckpt_dir = os.path.join(run_dir, "checkpoints")
    later = [
        f
        for f in os.listdir(ckpt_dir)
        if f.startswith("model_") and f.endswith(".pt") and int(f[6:-3]) > ckpt["iteration"]
    ]
    if not later:
        return
    aside = os.path.join(ckpt_dir, f"abandoned_after_{ckpt['iteration']}_{int(time.time())}")
    os.makedirs(aside)
    for f in later + (["best.pt"] if os.path.exists(os.path.join(ckpt_dir, "best.pt")) else []):
        os.replace(os.path.join(ckpt_dir, f), os.path.join(aside, f))
    best_file = os.path.join(ckpt_dir, f"model_{ckpt['best']['iteration']}.pt") if ckpt["best"] else None
    if best_file and os.path.exists(best_file):
        atomic_torch_save(
            torch.load(best_file, map_location="cpu", weights_only=False), os.path.join(ckpt_dir, "best.pt")
        )
    print(f"checkpoints after iteration {ckpt['iteration']} moved to {aside}")


def set_aside_summary(run_dir: str):
    """A finished run trains on (resumed with more --iterations, or from an older checkpoint): it is no longer
    finished, so its summary.json moves to summary_ended_at_<its last iteration>.json, never deleted. The plain
    command then resumes the run instead of reporting it finished; a new summary.json is written when it ends.
    Called when the first new iteration is logged (run_log.RunLog), so that a resume that trains nothing (its
    stopping rule already met) leaves the summary where it is."""
    path = os.path.join(run_dir, "summary.json")
    if not os.path.exists(path):
        return
    try:
        with open(path) as f:
            summary = json.load(f)
        last = summary.get("last_iteration", (summary.get("final") or {}).get("iteration", "unknown"))
    except (OSError, ValueError, AttributeError):  # unreadable or not a summary: set aside all the same
        last = "unknown"
    aside = os.path.join(run_dir, f"summary_ended_at_{last}.json")
    if os.path.exists(aside):  # the same stretch set aside before: keep both
        aside = aside[: -len(".json")] + f"_{int(time.time())}.json"
    os.replace(path, aside)
    print(f"the run's summary.json (ended at iteration {last}) moved to {aside}: the run trains on")


def lock_run_folder(run_dir: str):
    """One training process per run folder: a second one (the same command started again while the first still
    runs) would resume from the same checkpoint, truncate the logs the first is appending to and interleave its own.
    Takes an exclusive lock on <run_dir>/.lock, held until this process exits (the OS drops it on a crash)."""
    os.makedirs(run_dir, exist_ok=True)
    handle = open(os.path.join(run_dir, ".lock"), "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.seek(0)
        pid = handle.read().strip() or "?"
        handle.close()
        raise ConfigError(
            f"run folder {run_dir} is in use by another training process (pid {pid}); wait for it to finish or stop it"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle


class StopRequest:
    """SIGINT (Ctrl-C) or SIGTERM during training: the current iteration finishes and is checkpointed, then the run
    stops (exit status 128 + the signal); a second signal stops at once."""

    def __init__(self):
        self.signum, self.previous = None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.previous[sig] = signal.signal(sig, self.request)
        return self

    def request(self, signum, frame):
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def read_evaluations(run_dir: str) -> List[dict]:
    """The run's evaluations recorded in eval.jsonl, in iteration order."""
    path = os.path.join(run_dir, "eval.jsonl")
    if not os.path.exists(path):
        return []
    with open(path) as f:
        return sorted((json.loads(line) for line in f if line.strip()), key=lambda e: e["iteration"])


def recorded_evaluation(run_dir: str, iteration: int) -> Optional[dict]:
    """The eval.jsonl line of `iteration` (the last one, if a resume wrote it again), or None."""
    found = None
    try:
        with open(os.path.join(run_dir, "eval.jsonl")) as f:
            for line in f:
                row = json.loads(line)
                if row.get("iteration") == iteration:
                    found = row
    except (OSError, ValueError):
        return None
    return found


def print_summary(summary: dict, run_dir: str):
    """The end of a run in README's words: the headline (paper-cadence best) and whether it meets the reproduction
    rule, the same checkpoint on the test bank, the last-10 median, the final evaluation, and the best of all
    evaluations last (biased upward: a maximum over more noisy evaluations)."""
    print(
        f"{summary['task']} beta={summary['beta']:g} cap={summary['velocity_cap']} obs={summary['obs']} "
        f"seed={summary['seed']}: {summary['env_steps']:,} env steps in {summary['wall_s']:.0f} s"
    )
    headline = summary.get("paper_cadence_best")
    if headline is not None and "rule_met" in summary:
        print(
            f"  reproduction rule (paper-cadence best: success rate >= 0.9 and dwell >= 5 s): "
            f"{'met' if summary['rule_met'] else 'not met'}"
        )
    for name, e in (
        ("paper-cadence best", headline),
        ("  on the test bank", summary.get("paper_cadence_best_test")),
        ("last-10 median", summary.get("last10_median")),
        ("final", summary["final"]),
        ("  on the test bank", summary.get("final_test")),
        ("best of all (biased)", summary["best"]),
        ("  on the test bank", summary.get("best_test")),
    ):
        if e is not None:
            at = f"(it {e['iteration']})" if "iteration" in e else "(last 10)"
            print(
                f"  {name:20s} {at:10s}: success rate {e['success_rate']:.3f}, dwell {e['dwell']:.2f} s, "
                f"occupancy {e['occupancy']:.3f}"
            )
    print(f"  run folder: {run_dir}")


def prepare_run_folder(resume: Optional[str], runs_dir: str, run_name: str, cfg: dict, load: Callable[[str], dict]):
    """Decide the run folder and whether to resume; every check happens before anything is written. `load(path)`
    loads a checkpoint of this experiment (ConfigError otherwise) and sets its "path". Returns (run_dir, checkpoint
    or None, finished summary or None): --resume's checkpoint (refused if it is the latest and the budget is below
    what the run has done, or equal to it with a summary written); or <runs_dir>/<run_name>, refused if it holds a run
    with another config, finished if it has a summary, continued from its latest checkpoint if it has one."""
    if resume is not None:
        ckpt = load(resume)  # its "path" is a real path (symlinks, '..' and relative forms resolved)
        run_dir = os.path.dirname(os.path.dirname(ckpt["path"]))
        problem = unwritable_reason(run_dir)
        if problem:
            raise ConfigError(f"--resume {resume}: run folder {run_dir}: {problem}")
        done, latest = ckpt["iteration"] + 1, ckpt["path"] == os.path.realpath(latest_checkpoint(run_dir))
        # a run stopped after its last iteration but before its summary (the test-bank replay) is finished: the
        # loop trains nothing and the summary is written as at the end of the run
        ended = os.path.exists(os.path.join(run_dir, "summary.json"))
        # from the latest checkpoint: a budget below the run's (or equal, once finished) trains nothing; from an
        # older one: a budget that trains nothing from it would only set the later checkpoints aside
        if (cfg["iterations"] < done or (cfg["iterations"] == done and ended)) if latest else cfg["iterations"] <= done:
            raise ConfigError(
                f"--resume {resume}: the {'run' if latest else 'checkpoint'} has done {done} iterations; give "
                f"--iterations above {done} to continue it (given {cfg['iterations']}); nothing changed"
            )
        return run_dir, ckpt, None
    problem = unwritable_reason(runs_dir)
    if problem:
        raise ConfigError(f"--runs-dir {runs_dir}: {problem}; give a writable directory, or one that can be created")
    run_dir = os.path.join(runs_dir, run_name)
    problem = unwritable_reason(run_dir)
    if problem:
        raise ConfigError(f"run folder {run_dir}: {problem}; choose another --run-name or --runs-dir")
    config_path = os.path.join(run_dir, "config.json")
    if os.path.exists(config_path):
        with open(config_path) as f:
            saved = json.load(f)
        if saved != cfg:
            differing = sorted(k for k in set(saved) | set(cfg) if saved.get(k) != cfg.get(k))
            changes = "; ".join(f"{k}: {saved.get(k)!r} -> {cfg.get(k)!r}" for k in differing)
            raise ConfigError(
                f"run folder {run_dir} already exists with another config ({changes}); choose another --run-name "
                "or use --resume"
            )
        summary_path = os.path.join(run_dir, "summary.json")
        if os.path.exists(summary_path):
            with open(summary_path) as f:
                return run_dir, None, json.load(f)
        found = latest_checkpoint(run_dir)
        if found is not None:  # same experiment, interrupted: continue it
            return run_dir, load(found), None
    return run_dir, None, None
