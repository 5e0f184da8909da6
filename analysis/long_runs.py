"""Long runs that outlive one machine's uptime: commit each run's latest and best checkpoints with its records, and
continue it exactly on any machine, also a fresh one without runs/.

  python analysis/long_runs.py save               # every cpu-long run in runs/ -> results/long/<run>/ (commit it)
  python analysis/long_runs.py save --runs RUN ... # only these runs (any preset)
  python analysis/long_runs.py continue RUN       # results/long/RUN -> runs/RUN if that is newer, then train on
  python analysis/long_runs.py report             # results/long/<task>.png (success, dwell, r0 vs env steps) + table.md
  python analysis/long_runs.py test-bank          # best_test / final_test into each saved run's summary.json, by replay

results/long/<run>/ holds config.json, metrics.csv, eval.jsonl, summary.json (once finished; a continued run's
earlier one as summary_ended_at_<iteration>.json), segments.jsonl
(which machine trained which iterations: one line per save, see save_run) and checkpoints/{best.pt, model_<it>.pt}
with only the latest model_<it>.pt (each about 150 kB for the CPU preset's [64, 64] nets and 128 envs; metrics.csv
grows by about 0.24 kB per iteration). `continue` copies it back and runs
`python ppo_stabilize.py <the run's config as flags> --resume runs/<run>`: the checkpoint holds the networks,
optimizer, env state and every RNG, so the run continues exactly as if it had never stopped on a machine with the
same numerics signature (stabilize_utils.numerics.numerics_signature: CPU vendor, SIMD kernels, library versions)
and thread count (tests/test_long.py); with another thread count or kind of CPU, numpy's and torch's kernels may
round differently, so it continues from the same state but its numbers drift apart from an uninterrupted run's at
rounding level.
Nothing is lost: save never replaces a record with an older one, and continue sets an older runs/<run> aside.
"""

import csv
import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from typing import Annotated, Optional, Tuple, Union

import tyro

import ppo_stabilize as ps
from stabilize_utils.cli import ConfigError, parse_cli
from stabilize_utils.numerics import cpu_info, numerics_signature
from stabilize_utils.run_folder import atomic_write_json, latest_checkpoint
from stabilize_utils.statistics import best_of, run_statistics

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository (this file is in analysis/)

RECORDS = ("config.json", "metrics.csv", "eval.jsonl", "summary.json")
SEGMENTS = "segments.jsonl"


@dataclass
class Save:
    """Copy runs/<run> into results/long/<run>/: records, best.pt and the latest model_<it>.pt."""

    runs: Optional[Tuple[str, ...]] = None
    """run names under --runs-dir (None: every run there whose config.json has preset cpu-long)"""
    runs_dir: str = os.path.join(ROOT, "runs")
    """where the runs train"""
    long_dir: str = os.path.join(ROOT, "results", "long")
    """the committed copies"""


@dataclass
class Continue:
    """Put results/long/<run> back into runs/<run> (unless runs/ has it further along) and continue training it."""

    run: tyro.conf.Positional[str]
    """run name (a folder of --long-dir)"""
    iterations: Optional[int] = None
    """train to this many iterations instead of the run's config (ppo_stabilize.py --resume allows only this)"""
    sim_threads: int = 1
    """MuJoCo threads (the committed long runs: 1)"""
    torch_threads: int = 1
    """torch threads (the committed long runs: 1; another count continues, but not bit-exactly)"""
    progress: bool = False
    """show ppo_stabilize.py's progress bar"""
    runs_dir: str = os.path.join(ROOT, "runs")
    """where the run trains"""
    long_dir: str = os.path.join(ROOT, "results", "long")
    """the committed copies"""


@dataclass
class Report:
    """Per task: success rate and dwell at every evaluation against env steps (log axis), seeds overlaid."""

    long_dir: str = os.path.join(ROOT, "results", "long")
    """the committed copies"""


@dataclass
class ReplayTestBank:
    """Replay each saved run's best.pt and latest checkpoint on the held-out test bank and write best_test and
    final_test into its summary.json (as ppo_stabilize.py does at the end of a run); paths in it become relative."""

    runs: Optional[Tuple[str, ...]] = None
    """run names under --long-dir (None: every saved run there)"""
    long_dir: str = os.path.join(ROOT, "results", "long")
    """the committed copies"""


def latest_iteration(run_dir: str) -> int:
    path = latest_checkpoint(run_dir)
    return -1 if path is None else int(os.path.basename(path)[6:-3])


def segments_after_save(dest: str, saved_until: int, run_until: int) -> list:
    """dest's segments.jsonl lines plus the iterations this save adds (saved_until + 1 .. run_until), trained, as
    the documented workflow has it, on the machine that saves them: its numerics signature (an exact continuation
    holds between machines of one signature) and CPU model. Iterations saved before segments were kept get one line
    without a machine."""
    lines = []
    if os.path.exists(os.path.join(dest, SEGMENTS)):
        with open(os.path.join(dest, SEGMENTS)) as f:
            lines = [json.loads(line) for line in f if line.strip()]
    elif saved_until >= 0:
        lines.append(dict(iterations=[0, saved_until], machine="not recorded"))
    if run_until > saved_until:
        lines.append(
            dict(
                iterations=[saved_until + 1, run_until],
                machine=numerics_signature(),
                cpu=cpu_info("model name"),
                saved=time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            )
        )
    return lines


def save_run(run_dir: str, dest: str) -> str:
    """Copy one run's records and its best and latest checkpoints to dest, atomically (a temporary folder renamed
    over the old copy), unless dest already holds a later checkpoint, or the same one with every record file the run
    has; segments.jsonl gains the iterations saved."""
    latest = latest_checkpoint(run_dir)
    if latest is None:
        return f"{os.path.basename(run_dir)}: no checkpoint yet, not saved"
    saved_until, run_until = latest_iteration(dest), latest_iteration(run_dir)
    if saved_until > run_until:
        return f"{os.path.basename(run_dir)}: {dest} holds a later checkpoint, left as it is"
    records = [n for n in RECORDS if os.path.exists(os.path.join(run_dir, n))]
    records += sorted(n for n in os.listdir(run_dir) if n.startswith("summary_ended_at_"))  # set aside by a resume
    if saved_until == run_until and all(os.path.exists(os.path.join(dest, n)) for n in records):
        # nothing new to continue from (a finished run that a queue touched again rewrites only its clock)
        return f"{os.path.basename(run_dir)}: {dest} holds iteration {saved_until} already, left as it is"
    segments = segments_after_save(dest, saved_until, run_until)
    tmp = dest + ".saving"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(os.path.join(tmp, "checkpoints"))
    for name in records:
        shutil.copy2(os.path.join(run_dir, name), tmp)
    with open(os.path.join(tmp, SEGMENTS), "w") as f:
        f.writelines(json.dumps(line) + "\n" for line in segments)
    for path in (latest, os.path.join(run_dir, "checkpoints", "best.pt")):
        if os.path.exists(path):
            shutil.copy2(path, os.path.join(tmp, "checkpoints"))
    old = dest + ".old"
    if os.path.exists(dest):
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)
    return f"{os.path.basename(run_dir)}: saved iteration {run_until} to {dest}"


def cmd_save(args: Save) -> int:
    if not os.path.isdir(args.runs_dir):
        raise ConfigError(f"--runs-dir {args.runs_dir}: no such folder")
    names = args.runs
    if names is None:
        names = []
        for name in sorted(os.listdir(args.runs_dir)):
            config = os.path.join(args.runs_dir, name, "config.json")
            if os.path.isfile(config):
                with open(config) as f:
                    if json.load(f).get("preset") == "cpu-long":
                        names.append(name)
    missing = [n for n in names if not os.path.isfile(os.path.join(args.runs_dir, n, "config.json"))]
    if missing:
        raise ConfigError(f"--runs {' '.join(missing)}: not a run folder of {args.runs_dir}")
    os.makedirs(args.long_dir, exist_ok=True)
    for name in names:
        print(save_run(os.path.join(args.runs_dir, name), os.path.join(args.long_dir, name)))
    if not names:
        print(f"no cpu-long runs in {args.runs_dir}")
    return 0


def cmd_continue(args: Continue) -> int:
    saved, run_dir = os.path.join(args.long_dir, args.run), os.path.join(args.runs_dir, args.run)
    if not os.path.isfile(os.path.join(saved, "config.json")):
        raise ConfigError(f"{args.run}: not a saved run of {args.long_dir}")
    if latest_iteration(run_dir) >= latest_iteration(saved):
        print(
            f"{run_dir} is at iteration {latest_iteration(run_dir)}, the saved copy at {latest_iteration(saved)}: "
            "continuing runs/"
        )
    else:
        if os.path.exists(run_dir):  # older than the saved copy: set aside, never deleted
            aside = f"{run_dir}.older_{time.strftime('%Y%m%d_%H%M%S')}"
            os.replace(run_dir, aside)
            print(f"set the older {run_dir} aside as {aside}")
        os.makedirs(args.runs_dir, exist_ok=True)
        shutil.copytree(saved, run_dir)
        print(f"copied {saved} (iteration {latest_iteration(saved)}) to {run_dir}")
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    # the run's own config comes from its checkpoint; only the budget and the physics backend are given
    argv = ["--resume", run_dir, "--runs-dir", args.runs_dir, "--sim", cfg.get("sim", "mujoco")]
    argv += [] if args.iterations is None else ["--iterations", str(args.iterations)]
    argv += ["--sim-threads", str(args.sim_threads), "--torch-threads", str(args.torch_threads)]
    argv += ["--progress" if args.progress else "--no-progress"]
    print("python ppo_stabilize.py " + " ".join(argv))
    return ps.main(argv)


def run_label(cfg: dict) -> str:
    """A run among the long runs of one task: its seed and beta, and its cap and observation where they are not
    the defaults (raw e_v, full)."""
    label = f"seed {cfg['seed']}, β {cfg['beta']:g}"
    label += "" if cfg["velocity_cap"] is None else f", cap {cfg['velocity_cap']:g}"
    return label + ("" if cfg["obs"] == "full" else f", {cfg['obs']}")


LINE_STYLES = ("-", "--", ":", "-.")


def condition_of(cfg: dict) -> tuple:
    """What a long run varies besides its seed."""
    return cfg["beta"], cfg["velocity_cap"], cfg["obs"]


def condition_order(condition: tuple) -> tuple:
    """The plain condition (full observation, raw e_v, smallest beta) first: it gets the solid line."""
    beta, cap, obs = condition
    return obs != "full", cap or 0, beta  # a cap is > 0 (ps.resolve_config), so raw sorts first


def read_run(folder: str) -> dict:
    with open(os.path.join(folder, "config.json")) as f:
        cfg = json.load(f)
    evals = []
    if os.path.exists(os.path.join(folder, "eval.jsonl")):
        with open(os.path.join(folder, "eval.jsonl")) as f:
            evals = [json.loads(line) for line in f if line.strip()]
    wall = 0.0
    if os.path.exists(os.path.join(folder, "metrics.csv")):
        with open(os.path.join(folder, "metrics.csv")) as f:
            rows = list(csv.DictReader(f))
        wall = float(rows[-1]["wall_s"]) if rows else 0.0
    summary = None
    if os.path.exists(os.path.join(folder, "summary.json")):
        with open(os.path.join(folder, "summary.json")) as f:
            summary = json.load(f)
    evals.sort(key=lambda e: e["iteration"])
    best = best_of(evals)  # the run's own choice of its best evaluation
    return dict(name=os.path.basename(folder), cfg=cfg, evals=evals, wall_s=wall, summary=summary, best=best)


def single_evaluation_rule_met(cfg: dict, evals: list) -> bool:
    """The stopping rule before the median one: one evaluation with success >= stop_success and dwell >= stop_dwell.
    Runs it stopped keep their records; their standing is read with the median rule."""
    return ps.has_stopping_rule(cfg) and any(
        e["success_rate"] >= cfg["stop_success"] and e["dwell"] >= cfg["stop_dwell"] for e in evals
    )


def standing(run: dict) -> str:
    """Where a run (read_run) stands: 'stopping rule met' (the median of its last 10 evaluations), 'stopped at one
    evaluation' (by the single-evaluation rule, the median one not met), 'budget spent' (finished without either)
    or 'in progress'."""
    if ps.stop_rule_met(run["cfg"], run["evals"]):
        return "stopping rule met"
    if run["summary"] is None:
        return "in progress"
    if run["summary"].get("stop_rule_met") and single_evaluation_rule_met(run["cfg"], run["evals"]):
        return "stopped at one evaluation"
    return "budget spent"


def success_dwell(e: Optional[dict]) -> str:
    """An evaluation (or statistic) as 'success / dwell s'; '-' where there is none."""
    return "-" if e is None else f"{e['success_rate']:.3f} / {e['dwell']:.2f} s"


def cmd_report(args: Report) -> int:
    if not os.path.isdir(args.long_dir):
        raise ConfigError(f"--long-dir {args.long_dir}: no such folder")
    runs = [
        read_run(os.path.join(args.long_dir, n))
        for n in sorted(os.listdir(args.long_dir))
        if os.path.isfile(os.path.join(args.long_dir, n, "config.json"))
    ]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lines = [
        "| run | seed | β | cap | observation | iterations done / budget | env steps | wall-clock (h) | standing "
        "| paper-cadence best | last-10 median | final | best of all | best / final, test bank |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for task in dict.fromkeys(r["cfg"]["task"] for r in runs):
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.2))
        task_runs = [r for r in runs if r["cfg"]["task"] == task]
        # colour by seed, line style by condition (beta, cap, observation), so seeds and conditions read apart
        seeds = sorted({r["cfg"]["seed"] for r in task_runs})
        conditions = sorted({condition_of(r["cfg"]) for r in task_runs}, key=condition_order)
        for r in task_runs:
            steps = [e["env_steps"] for e in r["evals"]]
            style = dict(
                label=run_label(r["cfg"]),
                color=f"C{seeds.index(r['cfg']['seed']) % 10}",
                linestyle=LINE_STYLES[conditions.index(condition_of(r["cfg"])) % len(LINE_STYLES)],
                linewidth=1.2,
            )
            axes[0].plot(steps, [e["success_rate"] for e in r["evals"]], **style)
            axes[1].plot(steps, [e["dwell"] for e in r["evals"]], **style)
            axes[2].plot(steps, [e["mean_r0"] for e in r["evals"]], **style)  # shows a run that moves outside the set
            stats = run_statistics(r["evals"])
            test = r["summary"] or {}
            done = r["evals"][-1]["iteration"] + 1 if r["evals"] else 0
            cap = "-" if r["cfg"]["velocity_cap"] is None else f"{r['cfg']['velocity_cap']:g}"
            cells = [success_dwell(stats[k]) for k in ("paper_cadence_best", "last10_median", "final", "best_all")]
            cells.append(f"{success_dwell(test.get('best_test'))} / {success_dwell(test.get('final_test'))}")
            lines.append(
                f"| {r['name']} | {r['cfg']['seed']} | {r['cfg']['beta']:g} | {cap} | {r['cfg']['obs']} | "
                f"{done} / {r['cfg']['iterations']} | "
                f"{(r['evals'][-1]['env_steps'] if r['evals'] else 0) / 1e6:.1f}M | {r['wall_s'] / 3600:.2f} | "
                f"{standing(r)} | " + " | ".join(cells) + " |"
            )
        for ax, ylabel in zip(axes, ("success rate", "dwell (s)", "mean r0 per step")):
            ax.set_xscale("log")
            ax.set_xlabel("env steps")
            ax.set_ylabel(ylabel)
            ax.legend(fontsize=7)
        axes[0].set_ylim(0, 1.02)
        axes[1].set_ylim(bottom=0)
        presets = ", ".join(dict.fromkeys(r["cfg"]["preset"] for r in task_runs))
        fig.suptitle(f"{task}, {presets}: evaluation at every checkpoint", fontsize=10)
        fig.tight_layout()
        fig.savefig(os.path.join(args.long_dir, f"{task}.png"), dpi=110)
        plt.close(fig)
    with open(os.path.join(args.long_dir, "table.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def cmd_test_bank(args: ReplayTestBank) -> int:
    if not os.path.isdir(args.long_dir):
        raise ConfigError(f"--long-dir {args.long_dir}: no such folder")
    saved = sorted(
        n for n in os.listdir(args.long_dir) if os.path.isfile(os.path.join(args.long_dir, n, "config.json"))
    )
    names = saved if args.runs is None else list(args.runs)
    missing = [n for n in names if n not in saved]
    if missing:
        raise ConfigError(f"--runs {' '.join(missing)}: not a saved run of {args.long_dir}")
    for name in names:
        folder = os.path.join(args.long_dir, name)
        path = os.path.join(folder, "summary.json")
        if not os.path.exists(path):
            print(f"{name}: no summary.json (in progress), left as it is")
            continue
        with open(path) as f:
            summary = json.load(f)
        with open(os.path.join(folder, "config.json")) as f:
            cfg = json.load(f)
        summary.update(ps.test_bank_evaluation(cfg, folder, latest_iteration(folder), sim_threads=1))
        summary.pop("run_dir", None)  # an absolute path of the machine that trained it
        summary["run_name"] = name
        atomic_write_json(summary, path)
        b, f_ = summary["best_test"], summary["final_test"]
        print(
            f"{name}: test bank, best (it {b['iteration']}) {b['success_rate']:.3f} / {b['dwell']:.2f} s, "
            f"final (it {f_['iteration']}) {f_['success_rate']:.3f} / {f_['dwell']:.2f} s"
        )
    return 0


Cli = Union[
    Annotated[Save, tyro.conf.subcommand("save")],
    Annotated[Continue, tyro.conf.subcommand("continue")],
    Annotated[Report, tyro.conf.subcommand("report")],
    Annotated[ReplayTestBank, tyro.conf.subcommand("test-bank")],
]


def main(argv=None) -> int:
    args = parse_cli(Cli, argv)
    command = {Save: cmd_save, Continue: cmd_continue, Report: cmd_report, ReplayTestBank: cmd_test_bank}[type(args)]
    try:
        return command(args)
    except (ConfigError, ConfigError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
