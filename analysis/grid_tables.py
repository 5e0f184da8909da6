"""The paper's figures and tables from the records of sweep.py's grids, and tables of runs outside the grids.

  python analysis/grid_tables.py report beta      # results/beta/fig2_beta.{csv,png}, table.md, appc_*.{csv,png}
  python analysis/grid_tables.py collect --runs-dir runs --out results/planar_beta0 --beta 0   # table.md, table.json

report: Figs. 2, 3, 4, 6 (fig:beta_sweep, fig:no_obs, fig:clipping_performance, fig:completeness) from
results/<experiment>/<run name>/{summary.json, config.json, curves.csv}, plus App. C (fig:training_curves_return /
_loss): return and value loss per iteration, each seed smoothed by a centred 51-iteration moving average, mean +- std
over seeds. collect: runs outside these grids (the physics checks, the planar beta = 0 runs): copy their records into a
results folder and tabulate them per condition, mean +- population std over seeds. Bad input is one line on stderr
and exit status 2.
"""

import csv
import json
import math
import os
import shutil
import sys
from dataclasses import dataclass
from typing import Annotated, Dict, List, Literal, Optional, Tuple, Union

import numpy as np
import tyro

import ppo_stabilize
from stabilize_utils.cli import ROOT, ConfigError, parse_cli, unwritable_reason
from stabilize_utils.records import compact_number, display_path, read_json
from stabilize_utils.statistics import run_statistics
from sweep import GRIDS, ExperimentName  # the grids' definitions, as the tasks' are ppo_stabilize.py's


@dataclass
class Report:
    """Aggregate the records of one experiment into CSV, markdown and PNG figures like the paper's."""

    experiment: tyro.conf.Positional[ExperimentName]
    """the grid whose records to report"""
    results_dir: str = "results"
    """folder holding <experiment>/<run name>/ records; a relative path is taken from the current folder"""
    smooth: int = 51
    """App. C: centred moving-average window over iterations (odd; the paper's 51)"""
    iterations: Optional[int] = None
    """use only records with this many iterations (when records of several budgets exist for one point)"""
    preset: Optional[ppo_stabilize.Preset] = None
    """use only records of this ppo_stabilize.py --preset"""
    seeds: Optional[Tuple[int, ...]] = None
    """use only records of these seeds (e.g. 0 1 2, leaving out the seed-42 probe runs that share a folder)"""


@dataclass
class Collect:
    """Copy the records of runs outside the grids (e.g. runs/<name>/) into a results folder and tabulate them: per
    condition (task with its --speed-limit / --cart-damping setting, plus beta, observation and cap where those are
    kept apart), the seeds, final and best success and dwell (mean +- population std over seeds) and wall-clock."""

    runs_dir: Tuple[str, ...] = ("runs",)
    """folders holding run folders (ppo_stabilize.py's, or committed records with a summary.json each)"""
    name_prefix: Tuple[str, ...] = ()
    """keep runs whose folder name starts with one of these strings (none: every name)"""
    seeds: Optional[Tuple[int, ...]] = None
    """keep runs with these seeds (None: every seed)"""
    out: str = "results/planar_beta0"
    """results folder to write: <out>/<run name>/ (copied records), table.md, table.json"""
    beta: Optional[float] = 0.0
    """keep runs with this beta (None: every beta, each its own row)"""
    obs: Literal["full", "no-velocity", "any"] = "full"
    """keep runs with this observation mode ('any': every mode, each its own row)"""
    preset: ppo_stabilize.Preset = "cpu"
    """keep runs with this preset"""
    velocity_cap: Optional[float] = None
    """keep runs with this cap"""
    any_cap: bool = False
    """keep runs with any cap, each cap its own row"""


Cli = Union[Annotated[Report, tyro.conf.subcommand("report")], Annotated[Collect, tyro.conf.subcommand("collect")]]
FIGURE_FILES = {
    "beta": "fig2_beta",
    "no-velocity": "fig3_no_velocity",
    "cap": "fig4_cap",
    "completeness": "fig6_completeness",
}


# ----------------------------------------------------------------------------------------------------------------
# Report: Figs. 2, 3, 4, 6 (best evaluation per seed, mean +- population std over seeds, as the paper's bands) and
# App. C (training return, eq. appendix_mean_return, and value loss, eq. appendix_value_loss, per iteration).
# ----------------------------------------------------------------------------------------------------------------
# Numbers the paper states in its text (success, dwell s), to print beside ours; None where the text gives none.
PAPER_TEXT = {
    ("beta", "full", 0.0): {
        "acrobot": (1.00, 8.13),
        "pendubot": (0.973, 7.00),
        "cartpole": (1.00, 7.81),
        "double_cartpole": (1.00, 8.88),
        "quadcopter": (0.894, 10.09),
        "franka": (0.870, 14.86),
        "humanoid": (0.997, 6.74),
    },
    ("no-velocity", "no-velocity", 0.0): {
        "pendubot": (0.009, 2.34e-4),
        "quadcopter": (0.0, 0.0),
        "double_cartpole": (0.995, 0.0166),
        "cartpole": (0.755, 0.63),
        "franka": (None, 11.54),
        "humanoid": (None, 5.28),
    },
}
for key in (("no-velocity", "full", 0.0), ("cap", "raw", 0.0), ("cap", "capped", 0.0)):  # the same beta = 0 runs
    PAPER_TEXT[key] = PAPER_TEXT[("beta", "full", 0.0)]
PAPER_TEXT[("completeness", "Full", 0.0)] = {"franka": PAPER_TEXT[("beta", "full", 0.0)]["franka"]}  # Table 1 reward
PAPER_TEXT[("completeness", "Partial", 1e-3)] = {"franka": (None, 15.13)}
# Fig. 6 text: Partial at beta = 0 has P_v = 0.088 +- 0.030 (Full 0.759 +- 0.016); beta = 1e-3 repairs Partial to
# 15.13 +- 1.31 s dwell and P_v = 0.775 +- 0.071. Table 2 (seed 42 only): pendubot dwell 6.87 s (beta 0), 0.018 s
# (beta 1 raw), 5.72 s (beta 1 capped); franka 14.58, 0.008, 9.46 s.
PAPER_NOTES = {
    "cap": "paper, Table 2 (seed 42 only, best dwell): pendubot 6.87 s at beta 0, 0.018 s at beta 1 raw, 5.72 s at "
    "beta 1 capped; franka 14.58, 0.008, 9.46 s",
    "completeness": "paper, Fig. 6 text: Partial at beta 0 P_v = 0.088 +- 0.030 vs Full 0.759 +- 0.016; beta 1e-3 "
    "repairs Partial to 15.13 +- 1.31 s dwell, P_v = 0.775 +- 0.071",
}
# Fig. 6 occupancies, evaluation keys of the Franka task (its reported conditions): P_pR = E_{i,t}[C_p C_R] and
# P_v = E_{i,t}[C_v] (missing keys give empty cells and empty panels).
OCCUPANCY_KEYS = ("P_pR", "P_v")


def moving_average(x, window: int = 51) -> np.ndarray:
    """App. C: centred moving average over `window` (odd) iterations. Each value averages the iterations within
    +-window//2 that exist, so the window shrinks one-sidedly at the ends (value 0 averages x[0..window//2]).
    Non-finite entries (iterations in which no episode finished) are left out; an all-missing window gives NaN."""
    x = np.asarray(x, dtype=float)
    half, out = window // 2, np.full(len(x), np.nan)
    for i in range(len(x)):
        w = x[max(0, i - half) : i + half + 1]
        w = w[np.isfinite(w)]
        if len(w):
            out[i] = w.mean()
    return out


def mean_std(values) -> Tuple[float, float]:
    """Mean and population std (ddof = 0) over seeds, the paper's bands; NaNs are left out."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if not len(a):
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std(ddof=0))


def seed_mean_std(curves: List[np.ndarray]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Across-seed mean, population std and seed count per iteration of curves of possibly different lengths."""
    n = max(len(c) for c in curves)
    a = np.full((len(curves), n), np.nan)
    for i, c in enumerate(curves):
        a[i, : len(c)] = c
    count = np.isfinite(a).sum(axis=0)
    safe = np.where(np.isfinite(a), a, 0.0)
    mean = np.where(count > 0, safe.sum(axis=0) / np.maximum(count, 1), np.nan)
    var = np.where(
        count > 0, (np.where(np.isfinite(a), (a - mean) ** 2, 0.0)).sum(axis=0) / np.maximum(count, 1), np.nan
    )
    return mean, np.sqrt(var), count


def condition_of(experiment: str, cfg: dict) -> Optional[str]:
    for label, flags in GRIDS[experiment].conditions:
        if all(cfg.get(k) == v for k, v in flags.items()):
            return label
    return None


def evaluations_from_curves(path: str) -> List[dict]:
    """A record's evaluations in iteration order, from the eval_* columns of its curves.csv (the rows that have
    one), as run_statistics reads them."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("eval_dwell")]
    return [
        dict(
            iteration=int(r["iteration"]),
            env_steps=int(float(r["env_steps"])),
            **{k[5:]: float(v) for k, v in r.items() if k.startswith("eval_") and v != ""},
        )
        for r in rows
    ]


def record_statistics(summary: dict, curves: str) -> dict:
    """The reported statistics of one record (docs/ppo_stabilize.md, Reported statistics): paper-cadence best,
    final, last-10 median and best of all from its evaluations, and best.pt on the test bank where recorded."""
    stats = run_statistics(evaluations_from_curves(curves))
    stats.update(test=summary.get("best_test"), final_test=summary.get("final_test"))
    return stats


def load_records(experiment: str, args: Report) -> List[dict]:
    folder = os.path.join(ROOT, args.results_dir, experiment)
    if not os.path.isdir(folder):
        raise ConfigError(
            f"no records in {os.path.join(args.results_dir, experiment)}/; run `python sweep.py {experiment}` first"
        )
    records, seen = [], {}
    for name in sorted(os.listdir(folder)):
        if ".tmp" in name:  # a record being written (or left by a killed driver)
            continue
        cfg = read_json(os.path.join(folder, name, "config.json"))
        summary = read_json(os.path.join(folder, name, "summary.json"))
        if cfg is None or summary is None or not os.path.exists(os.path.join(folder, name, "curves.csv")):
            continue
        if (
            (args.iterations is not None and cfg["iterations"] != args.iterations)
            or (args.preset is not None and cfg["preset"] != args.preset)
            or (args.seeds is not None and cfg["seed"] not in args.seeds)
        ):
            continue
        condition = condition_of(experiment, cfg)
        if condition is None:
            continue
        rec = dict(
            name=name,
            cfg=cfg,
            summary=summary,
            condition=condition,
            task=cfg["task"],
            beta=cfg["beta"],
            seed=cfg["seed"],
            curves=os.path.join(folder, name, "curves.csv"),
        )
        rec["stats"] = record_statistics(summary, rec["curves"])
        key = (rec["task"], condition, rec["beta"], rec["seed"])
        if key in seen:
            raise ConfigError(
                f"{experiment}: two records for {rec['task']} {condition} beta={rec['beta']:g} seed="
                f"{rec['seed']} ({seen[key]}, {name}); choose one budget with --iterations/--preset"
            )
        seen[key] = name
        records.append(rec)
        for other in GRIDS[experiment].same_at_beta0:  # beta = 0: the capped reward is the raw one
            if rec["beta"] == 0.0 and condition == GRIDS[experiment].conditions[0][0]:
                records.append(dict(rec, condition=other))
    if not records:
        raise ConfigError(
            f"no complete records in {os.path.join(args.results_dir, experiment)}/ (with the filters given)"
        )
    return records


# row key prefix -> the statistic of record_statistics; "cadence" (paper-cadence best) is the headline
STATISTICS = (
    ("cadence", "paper_cadence_best"),
    ("last10", "last10_median"),
    ("final", "final"),
    ("best", "best_all"),
    ("test", "test"),
)


def aggregate(experiment: str, records: List[dict]) -> List[dict]:
    """One row per (task, condition, beta): each statistic of STATISTICS, mean +- population std over seeds (NaN
    where a seed has none, e.g. no test-bank figure in a record made before the test bank)."""
    groups = {}
    for r in records:
        groups.setdefault((r["task"], r["condition"], r["beta"]), []).append(r)
    rows = []
    for (task, condition, beta), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["seed"])
        row = dict(
            task=task,
            condition=condition,
            beta=beta,
            n_seeds=len(rs),
            seeds=" ".join(str(r["seed"]) for r in rs),
            iterations=" ".join(sorted({str(r["cfg"]["iterations"]) for r in rs})),
            env_steps=" ".join(sorted({str(r["summary"]["env_steps"]) for r in rs})),
            wall_min=mean_std([r["summary"]["wall_s"] / 60 for r in rs])[0],
        )
        for which, statistic in STATISTICS:
            for key, short in (
                ("dwell", "dwell"),
                ("success_rate", "success"),
                *((k, k) for k in (OCCUPANCY_KEYS if experiment == "completeness" else ())),
            ):
                vals = [(r["stats"][statistic] or {}).get(key, float("nan")) for r in rs]
                row[f"{which}_{short}_mean"], row[f"{which}_{short}_std"] = mean_std(vals)
                row[f"{which}_{short}_per_seed"] = vals  # in the order of "seeds"
        rows.append(row)
    order, conditions = list(ppo_stabilize.TASKS), [label for label, _ in GRIDS[experiment].conditions]
    rows.sort(
        key=lambda r: (
            order.index(r["task"]) if r["task"] in order else len(order),
            r["task"],
            conditions.index(r["condition"]),
            r["beta"],
        )
    )
    return rows


def csv_value(value) -> str:
    """A CSV value: floats by compact_number, per-seed lists space-separated in the row's seed order."""
    if isinstance(value, list):
        return " ".join(csv_value(v) for v in value)
    return compact_number(value) if isinstance(value, float) else value


def write_csv(path: str, rows: List[dict]):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: csv_value(v) for k, v in row.items()})


def mean_pm_std(mean: float, std: float, digits: int = 2) -> str:
    return "-" if not math.isfinite(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def seeds_mean_pm_std(per_seed: List[float], seeds: str, digits: int = 2) -> str:
    """mean ± std over the seeds that have a value (NaN: none recorded); where only some have one, the cell names
    them (one seed: its value alone), so that a mean is never read as covering seeds it does not."""
    have = [seed for seed, v in zip(seeds.split(), per_seed) if math.isfinite(v)]
    mean, std = mean_std(per_seed)
    if not have or len(have) == len(per_seed):
        return mean_pm_std(mean, std, digits)
    if len(have) == 1:
        return f"{mean:.{digits}f} (seed {have[0]})"
    return f"{mean_pm_std(mean, std, digits)} (seeds {' '.join(have)})"


def markdown_table(experiment: str, rows: List[dict]) -> str:
    occ = experiment == "completeness"
    head = (
        [
            "task",
            "condition",
            "β",
            "seeds",
            "iterations",
            "env steps / run",
            "min / run",
            "dwell (s), paper-cadence best",
            "success, paper-cadence best",
            "dwell (s), last-10 median",
            "dwell (s), final",
            "dwell (s), best of all",
            "dwell (s), best.pt on the test bank",
        ]
        + (["P_pR, paper-cadence best", "P_v, paper-cadence best"] if occ else [])
        + ["paper success, dwell (s)"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        paper = PAPER_TEXT.get((experiment, r["condition"], r["beta"]), {}).get(r["task"])
        paper_cell = "-" if paper is None else ", ".join("-" if v is None else f"{v:g}" for v in paper)
        steps = " ".join(f"{int(s) / 1e6:.1f}M" if int(s) >= 10**5 else s for s in r["env_steps"].split())
        cells = [
            r["task"],
            r["condition"],
            f"{r['beta']:g}",
            r["seeds"],
            r["iterations"],
            steps,
            f"{r['wall_min']:.1f}",
            mean_pm_std(r["cadence_dwell_mean"], r["cadence_dwell_std"]),
            mean_pm_std(r["cadence_success_mean"], r["cadence_success_std"], 3),
            mean_pm_std(r["last10_dwell_mean"], r["last10_dwell_std"]),
            mean_pm_std(r["final_dwell_mean"], r["final_dwell_std"]),
            mean_pm_std(r["best_dwell_mean"], r["best_dwell_std"]),
            seeds_mean_pm_std(r["test_dwell_per_seed"], r["seeds"]),
        ]
        if occ:
            cells += [mean_pm_std(r[f"cadence_{k}_mean"], r[f"cadence_{k}_std"], 3) for k in OCCUPANCY_KEYS]
        lines.append("| " + " | ".join(cells + [paper_cell]) + " |")
    lines.append("")
    lines.append(
        "Mean ± population std over seeds. Paper-cadence best: the best of 16 evaluations evenly spaced over the "
        "run, as the paper's checkpoints (the headline); last-10 median: the median of the last 10 evaluations; "
        "final: the last; best of all: the best over every evaluation (biased upward); test bank: best.pt on the "
        "test bank ('-' for records made before it; where only some seeds have it, the cell names them)."
    )
    if experiment in PAPER_NOTES:
        lines.append(PAPER_NOTES[experiment] + ".")
    return "\n".join(lines) + "\n"


def plot_band(ax, x, mean, std, per_seed=None, bounds=(0.0, None), **style):
    """Mean line with a +- std band cut to the metric's range `bounds` (dwell >= 0, rates in [0, 1]), and each
    seed's value as a point beside it."""
    mean, std = np.asarray(mean, float), np.asarray(std, float)
    (line,) = ax.plot(x, mean, marker="o", markersize=4, **style)  # markers: a one-beta grid is still visible
    lo, hi = bounds
    ax.fill_between(
        x, np.clip(mean - std, lo, hi), np.clip(mean + std, lo, hi), color=line.get_color(), alpha=0.2, linewidth=0
    )
    if per_seed is not None:
        for xi, values in zip(x, per_seed):
            offsets = np.linspace(-0.12, 0.12, len(values)) if len(values) > 1 else np.zeros(1)
            ax.scatter(xi + offsets, values, s=9, color=line.get_color(), alpha=0.6, linewidths=0, zorder=3)
    return line


def beta_axis(ax, betas):
    ax.set_xticks(range(len(betas)), [f"{b:g}" for b in betas])
    ax.set_xlabel("β")


def panels(plt, n: int, width: float = 3.6, height: float = 2.8):
    """n panels, at most 4 per row; unused panels hidden."""
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


def plot_fig2(plt, rows, path):
    """Fig. 2: per task, dwell (blue solid) and success (green dashed) vs beta, mean +- population std."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = panels(plt, len(tasks))
    for ax, task in zip(axes.flat, tasks):
        rs = sorted((r for r in rows if r["task"] == task), key=lambda r: r["beta"])
        x = range(len(rs))
        plot_band(
            ax,
            x,
            [r["cadence_dwell_mean"] for r in rs],
            [r["cadence_dwell_std"] for r in rs],
            [r["cadence_dwell_per_seed"] for r in rs],
            color="tab:blue",
            label="dwell",
        )
        ax.set_ylabel("dwell (s), paper-cadence best", color="tab:blue")
        ax2 = ax.twinx()
        plot_band(
            ax2,
            x,
            [r["cadence_success_mean"] for r in rs],
            [r["cadence_success_std"] for r in rs],
            [r["cadence_success_per_seed"] for r in rs],
            bounds=(0.0, 1.0),
            color="tab:green",
            linestyle="--",
            label="success",
        )
        ax2.set_ylim(-0.05, 1.05)
        ax2.set_ylabel("success rate", color="tab:green")
        beta_axis(ax, [r["beta"] for r in rs])
        seeds = sorted({r["n_seeds"] for r in rs})
        ax.set_title(f"{task} ({seeds[0] if len(seeds) == 1 else f'{seeds[0]}-{seeds[-1]}'} seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig3(plt, rows, path):
    """Fig. 3: bars of dwell (left) and success (right) at the paper-cadence best, full vs no-velocity, per task."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.6 * len(tasks)) * 2, 3.2), squeeze=False)
    width = 0.38
    metrics = (("cadence_dwell", "dwell (s), paper-cadence best"), ("cadence_success", "success rate"))
    for ax, (metric, ylabel) in zip(axes[0], metrics):
        for j, (condition, color) in enumerate((("full", "tab:blue"), ("no-velocity", "tab:orange"))):
            vals = [next((r for r in rows if r["task"] == t and r["condition"] == condition), None) for t in tasks]
            xs = [i + (j - 0.5) * width for i in range(len(tasks))]
            means = np.array([v[f"{metric}_mean"] if v else np.nan for v in vals])
            stds = np.array([v[f"{metric}_std"] if v else 0.0 for v in vals])
            hi = 1.0 if metric == "cadence_success" else np.inf  # error bars stay inside the metric's range
            ax.bar(
                xs,
                means,
                width,
                yerr=[np.minimum(stds, np.nan_to_num(means)), np.minimum(stds, hi - np.nan_to_num(means))],
                capsize=3,
                color=color,
                label=condition,
            )
            for xi, v in zip(xs, vals):  # each seed as a point
                if v:
                    seed_values = v[f"{metric}_per_seed"]
                    ax.scatter(
                        xi + np.linspace(-0.1, 0.1, len(seed_values)),
                        seed_values,
                        s=9,
                        color="black",
                        alpha=0.6,
                        linewidths=0,
                        zorder=3,
                    )
        ax.set_xticks(range(len(tasks)), tasks)
        ax.set_ylabel(ylabel)
    axes[0][1].set_ylim(0, 1.05)
    fig.legend(*axes[0][0].get_legend_handles_labels(), loc="upper center", ncol=2)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_over_beta(plt, rows, path, metrics, conditions):
    """Figs. 4 and 6: metric vs beta, one curve per condition (mean +- population std). Several tasks (Fig. 4): a
    row per metric, a column per task; one task (Fig. 6): one row, a column per metric."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    betas = sorted({r["beta"] for r in rows})
    layout = [[(tasks[0], m) for m in metrics]] if len(tasks) == 1 else [[(t, m) for t in tasks] for m in metrics]
    fig, axes = plt.subplots(
        len(layout), len(layout[0]), figsize=(3.8 * len(layout[0]), 2.9 * len(layout)), squeeze=False
    )
    for i, line in enumerate(layout):
        for j, (task, (metric, ylabel)) in enumerate(line):
            ax = axes[i][j]
            for condition, style in conditions:
                rs = sorted(
                    (r for r in rows if r["task"] == task and r["condition"] == condition), key=lambda r: r["beta"]
                )
                if rs:
                    plot_band(
                        ax,
                        [betas.index(r["beta"]) for r in rs],
                        [r[f"{metric}_mean"] for r in rs],
                        [r[f"{metric}_std"] for r in rs],
                        [r[f"{metric}_per_seed"] for r in rs],
                        bounds=(0.0, None if metric.endswith("dwell") else 1.0),
                        label=condition,
                        **style,
                    )
            beta_axis(ax, betas)
            ax.set_ylabel(ylabel)
            ax.set_title(task if len(tasks) > 1 else ylabel)
            ax.legend(fontsize=8)
    if len(tasks) == 1:
        fig.suptitle(tasks[0])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def read_curve(path: str, column: str) -> np.ndarray:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    out = np.full(max((int(r["iteration"]) for r in rows), default=-1) + 1, np.nan)
    for r in rows:
        value = r.get(column, "")
        out[int(r["iteration"])] = float(value) if value not in ("", None) else np.nan
    return out


def training_curves(records: List[dict], window: int) -> List[dict]:
    """App. C: per (task, condition, beta) and iteration, the across-seed mean and std of the smoothed return and
    value loss (each seed smoothed first)."""
    groups = {}
    for r in records:
        groups.setdefault((r["task"], r["condition"], r["beta"]), []).append(r)
    curves = []
    for (task, condition, beta), rs in groups.items():
        entry = dict(task=task, condition=condition, beta=beta)
        for column in ("mean_return", "value_loss"):
            smoothed = [moving_average(read_curve(r["curves"], column), window) for r in rs]
            entry[column] = seed_mean_std(smoothed)
        curves.append(entry)
    return curves


def plot_training(plt, curves, column, ylabel, title, path, log_y=False):
    """App. C: one panel per task, one curve per (condition, beta): smoothed per seed, then mean +- std over seeds.
    log_y (value loss, >= 0): log axis, the band's lower edge cut at a tenth of the panel's smallest mean."""
    order = list(ppo_stabilize.TASKS)
    tasks = sorted(dict.fromkeys(c["task"] for c in curves), key=lambda t: (order.index(t) if t in order else 99, t))
    fig, axes = panels(plt, len(tasks), width=4.2, height=3.0)
    cmap = plt.get_cmap("viridis")
    conditions = list(dict.fromkeys(c["condition"] for c in curves))
    for ax, task in zip(axes.flat, tasks):
        cs = sorted(
            (c for c in curves if c["task"] == task), key=lambda c: (conditions.index(c["condition"]), c["beta"])
        )
        betas = sorted({c["beta"] for c in cs})
        means = np.concatenate([c[column][0] for c in cs])
        floor = np.nanmin(means[means > 0]) / 10 if log_y and (means > 0).any() else -np.inf
        for c in cs:
            mean, std, _ = c[column]
            color = cmap(betas.index(c["beta"]) / max(1, len(betas) - 1) * 0.85)
            style = ["-", "--", ":", "-."][conditions.index(c["condition"]) % 4]
            (line,) = ax.plot(
                np.arange(len(mean)),
                mean,
                color=color,
                linestyle=style,
                label=f"{c['condition']} β={c['beta']:g}" if len(conditions) > 1 else f"β={c['beta']:g}",
            )
            ax.fill_between(
                np.arange(len(mean)), np.maximum(mean - std, floor), mean + std, color=color, alpha=0.15, linewidth=0
            )
        if log_y:
            ax.set_yscale("log")
        ax.set_title(task)
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(args: Report) -> int:
    experiment = args.experiment
    if experiment not in GRIDS:
        raise ConfigError(f"unknown experiment {experiment!r}; choose one of: {', '.join(GRIDS)}")
    if args.smooth < 1 or args.smooth % 2 == 0:
        raise ConfigError(f"--smooth must be an odd number >= 1 (a centred window), got {args.smooth}")
    if args.preset is not None and args.preset not in ppo_stabilize.PRESETS:
        raise ConfigError(f"unknown --preset {args.preset!r}; choose one of: {', '.join(ppo_stabilize.PRESETS)}")
    records = load_records(experiment, args)
    problem = unwritable_reason(os.path.join(ROOT, args.results_dir, experiment))
    if problem:  # the figures and tables are written beside the records
        raise ConfigError(f"--results-dir {args.results_dir}: {os.path.join(args.results_dir, experiment)}: {problem}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = os.path.join(ROOT, args.results_dir, experiment)
    base = os.path.join(out, FIGURE_FILES[experiment])
    rows = aggregate(experiment, records)
    write_csv(base + ".csv", rows)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(markdown_table(experiment, rows))
    if experiment == "beta":
        plot_fig2(plt, rows, base + ".png")
    elif experiment == "no-velocity":
        plot_fig3(plt, rows, base + ".png")
    elif experiment == "cap":
        plot_over_beta(
            plt,
            rows,
            base + ".png",
            (("cadence_dwell", "dwell (s), paper-cadence best"), ("cadence_success", "success rate")),
            (("raw", dict(color="tab:red")), ("capped", dict(color="tab:blue", linestyle="--"))),
        )
    else:
        plot_over_beta(
            plt,
            rows,
            base + ".png",
            (
                ("cadence_dwell", "dwell (s), paper-cadence best"),
                ("cadence_success", "success rate"),
                *((f"cadence_{k}", k) for k in OCCUPANCY_KEYS),
            ),
            (("Full", dict(color="tab:blue")), ("Partial", dict(color="tab:orange", linestyle="--"))),
        )
    curves = training_curves(records, args.smooth)
    curve_rows = []
    for c in curves:
        (rm, rsd, _), (vm, vsd, n) = c["mean_return"], c["value_loss"]
        for it in range(len(rm)):
            curve_rows.append(
                dict(
                    task=c["task"],
                    condition=c["condition"],
                    beta=c["beta"],
                    iteration=it,
                    n_seeds=int(n[it]),
                    return_mean=rm[it],
                    return_std=rsd[it],
                    value_loss_mean=vm[it],
                    value_loss_std=vsd[it],
                )
            )
    write_csv(os.path.join(out, "appc_curves.csv"), curve_rows)
    how = f"each seed smoothed by a centred {args.smooth}-iteration moving average, then mean ± std over seeds"
    plot_training(
        plt,
        curves,
        "mean_return",
        "mean return",
        f"training return (eq. appendix_mean_return); {how}",
        os.path.join(out, "appc_return.png"),
    )
    plot_training(
        plt,
        curves,
        "value_loss",
        "value loss",
        f"value loss (eq. appendix_value_loss); {how}",
        os.path.join(out, "appc_value_loss.png"),
        log_y=True,
    )
    n_fail = (
        sum(1 for _ in open(os.path.join(out, "failures.jsonl")))
        if os.path.exists(os.path.join(out, "failures.jsonl"))
        else 0
    )
    rel = display_path(out)
    print(
        f"{experiment}: {len(records)} records, {len(rows)} points -> {rel}/{FIGURE_FILES[experiment]}.csv/.png, "
        f"{rel}/table.md, {rel}/appc_curves.csv, appc_return.png, appc_value_loss.png"
        + (f" ({n_fail} failed attempts logged in failures.jsonl)" if n_fail else "")
    )
    print(markdown_table(experiment, rows), end="")
    return 0


# ----------------------------------------------------------------------------------------------------------------
# Collect: runs outside the grids, one row per condition (the physics checks, the planar beta = 0 runs)
# ----------------------------------------------------------------------------------------------------------------
RECORD_FILES = ("summary.json", "eval.jsonl", "metrics.csv", "config.json", "curves.csv")


def collect_row_label(summary: dict, config: dict, args: Collect) -> str:
    """The table row of a run: its task and physics setting, plus its beta, observation and cap where those vary."""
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


def collect_runs(args: Collect) -> Dict[str, List[dict]]:
    """The summaries kept by the filters, per condition; their record files are copied to <out>/<run name>/."""
    for folder in args.runs_dir:
        if not os.path.isdir(folder):
            raise ConfigError(f"--runs-dir {folder} is not a folder")
    by_condition = {}
    for folder in args.runs_dir:
        for name in sorted(os.listdir(folder)):
            summary = read_json(os.path.join(folder, name, "summary.json"))
            if summary is None or (args.name_prefix and not name.startswith(args.name_prefix)):
                continue
            config = read_json(os.path.join(folder, name, "config.json")) or {}
            if (
                summary["preset"] != args.preset
                or args.beta not in (None, summary["beta"])
                or args.obs not in ("any", summary["obs"])
                or not (args.any_cap or summary["velocity_cap"] == args.velocity_cap)
                or (args.seeds is not None and summary["seed"] not in args.seeds)
            ):
                continue
            dest = os.path.join(args.out, name)
            if os.path.abspath(dest) != os.path.abspath(os.path.join(folder, name)):
                os.makedirs(dest, exist_ok=True)
                for file in RECORD_FILES:
                    if os.path.exists(os.path.join(folder, name, file)):
                        shutil.copy(os.path.join(folder, name, file), os.path.join(dest, file))
            stats = run_statistics(run_folder_evaluations(os.path.join(folder, name)))
            by_condition.setdefault(collect_row_label(summary, config, args), []).append(dict(summary, stats=stats))
    return by_condition


def run_folder_evaluations(folder: str) -> List[dict]:
    """A run folder's or record's evaluations in iteration order: eval.jsonl, else curves.csv's eval_* columns."""
    path = os.path.join(folder, "eval.jsonl")
    if os.path.exists(path):
        with open(path) as f:
            lines = [json.loads(line) for line in f if line.strip()]
        evals = [e for e in lines if "iteration" in e and "dwell" in e]
        if evals:
            return sorted(evals, key=lambda e: e["iteration"])
    curves = os.path.join(folder, "curves.csv")
    return evaluations_from_curves(curves) if os.path.exists(curves) else []


def collect_table(by_condition: Dict[str, List[dict]]) -> Tuple[dict, str]:
    """(table.json's rows, table.md): per condition, mean +- population std over seeds of the paper-cadence best,
    the last-10 median, the final and the best of all evaluations, beside the paper's beta = 0 numbers where the runs
    are the paper's beta = 0 full-observation ones."""
    table, lines = (
        {},
        [
            "| task | seeds | env steps | wall-clock per run | paper-cadence best success "
            "| paper-cadence best dwell (s) | last-10 median dwell (s) | final success | final dwell (s) "
            "| best of all dwell (s) | paper success | paper dwell (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ],
    )
    fmt3 = lambda ms, d=3: f"{ms[0]:.{d}f} ± {ms[1]:.{d}f}"  # noqa: E731
    for label, runs in by_condition.items():
        row = dict(
            seeds=sorted(r["seed"] for r in runs),
            env_steps=runs[0]["env_steps"],
            wall_s=mean_std([r["wall_s"] for r in runs]),
            machine=runs[0]["machine"],
        )
        for which in ("final", "best"):
            row[f"{which}_success"] = mean_std([r[which]["success_rate"] for r in runs])
            row[f"{which}_dwell"] = mean_std([r[which]["dwell"] for r in runs])
        for which, statistic in (("cadence", "paper_cadence_best"), ("last10", "last10_median")):
            for key, short in (("success_rate", "success"), ("dwell", "dwell")):
                row[f"{which}_{short}"] = mean_std([(r["stats"][statistic] or {}).get(key, math.nan) for r in runs])
        table[label] = row
        beta0 = runs[0]["obs"] == "full" and runs[0]["beta"] == 0
        paper = PAPER_TEXT[("beta", "full", 0.0)].get(runs[0]["task"], ("-", "-")) if beta0 else ("-", "-")
        lines.append(
            f"| {label} | {','.join(map(str, row['seeds']))} | {row['env_steps'] / 1e6:.1f}M | "
            f"{row['wall_s'][0] / 60:.1f} min | {fmt3(row['cadence_success'])} | {fmt3(row['cadence_dwell'], 2)} | "
            f"{fmt3(row['last10_dwell'], 2)} | {fmt3(row['final_success'])} | {fmt3(row['final_dwell'], 2)} | "
            f"{fmt3(row['best_dwell'], 2)} | {paper[0]} | {paper[1]} |"
        )
    return table, "\n".join(lines) + "\n"


def collect(args: Collect) -> int:
    table, markdown = collect_table(collect_runs(args))
    os.makedirs(args.out, exist_ok=True)
    for file, text in (("table.json", json.dumps(table, indent=2)), ("table.md", markdown)):
        with open(os.path.join(args.out, file + ".tmp"), "w") as f:
            f.write(text)
        os.replace(os.path.join(args.out, file + ".tmp"), os.path.join(args.out, file))
    print(markdown, end="")
    return 0


def main(argv=None) -> int:
    args = parse_cli(Cli, argv)
    if isinstance(args, Report):  # the folder flag: from the current folder, as ppo_stabilize.py's
        args.results_dir = os.path.abspath(args.results_dir)
    try:
        return report(args) if isinstance(args, Report) else collect(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
