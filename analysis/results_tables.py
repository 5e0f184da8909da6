"""Render the generated tables of RESULTS.md (and README.md's verdict table) from the committed records in results/.

  python analysis/results_tables.py              # rewrite every generated block of RESULTS.md and README.md in place
  python analysis/results_tables.py --check      # exit 1 and name the blocks that differ from the records
  python analysis/results_tables.py --print fig3 # print one block's text (or several: --print fig3 verdict)

A generated block is the text between `<!-- BEGIN GENERATED: <name> -->` and `<!-- END GENERATED: <name> -->`;
nothing outside the blocks is touched. Every block is computed from the records alone:
results/<experiment>/<run name>/{config.json, summary.json, curves.csv} (through analysis/grid_tables.py's
load_records, aggregate and markdown_table, the code of `python analysis/grid_tables.py report`),
results/to_ipopt/records.jsonl (to_ipopt.py's summarize and format_table), results/probe/table2.csv and
results/physics/speed_limit/probe/table2.csv (probe_critic.py's table2.md format),
results/physics/{speed_limit,cart_damping}/<run>/ (`python analysis/grid_tables.py collect`'s table, computed in a
scratch folder), results/toy/*.json, and results/speed/ (benchmarks' records, through their own report code).
README.md holds the `findings` (its summary), `main-job`, `verdict` and `task-clock` blocks, docs/to_ipopt.md and
docs/ppo_stabilize.md their speed tables, RESULTS.md every other block (BLOCKS below); the claims' wording is the
one hand-written column, kept in VERDICTS below. Bad input (a missing record folder, an unknown or unclosed block)
is one line on stderr and exit status 2.
"""

import contextlib
import csv
import io
import json
import math
import os
import re
import sys
import tempfile
from dataclasses import dataclass, fields
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
import scipy.stats

import ppo_stabilize
import sweep
from analysis import flip_rate, grid_tables, hold_window, long_runs, record_stays
from benchmarks import compare
from stabilize_utils.cli import ConfigError, parse_cli
from stabilize_utils.statistics import (
    LAST_EVALUATIONS,
    RULE_DWELL,
    RULE_SUCCESS,
    median_of_last,
    meets_rule,
    run_statistics,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository (this file is in analysis/)


@dataclass
class Args:
    check: bool = False
    """compare instead of write: exit 1 and name every block that differs from what the records give"""
    results_dir: str = "results"
    """folder holding the committed records (<experiment>/<run name>/, to_ipopt/, probe/, physics/, toy/); relative
    paths are taken from the repository root"""
    files: Tuple[str, ...] = ("RESULTS.md", "README.md", "docs/to_ipopt.md", "docs/ppo_stabilize.md")
    """markdown files whose generated blocks to rewrite or check (README.md: findings, main job, verdict, task clock;
    to_ipopt.md: its solve-time table; ppo_stabilize.md: its speed tables); relative to the repository root"""
    print: Optional[Tuple[str, ...]] = None
    """print these blocks' text to stdout and write nothing"""
    mixed_commits: bool = False
    """allow the grids' records to come from several commits (or some without a recorded commit); refused without
    it, so that a table never mixes code versions unsaid"""


PAPER_SEEDS = next(f.default for f in fields(sweep.GridArgs) if f.name == "seeds")  # the paper's five: 0 1 2 3 42
BEGIN, END = "<!-- BEGIN GENERATED: {} -->", "<!-- END GENERATED: {} -->"
MARKER = re.compile(r"<!-- (BEGIN|END) GENERATED: ([A-Za-z0-9_.-]+) -->")
# the blocks each file must hold; None: every block that has no home of its own elsewhere
SPEED_BLOCKS = ("speed-framework-overhead", "speed-physics-call-run1", "speed-physics-call-run2")
EXPECTED = {
    "RESULTS.md": None,
    "README.md": ("findings", "main-job", "verdict", "task-clock"),
    "to_ipopt.md": ("ipopt-solve-time",),
    "ppo_stabilize.md": (*SPEED_BLOCKS, "compile-check"),
}
HOMED_ELSEWHERE = ("findings", "main-job", "verdict", "task-clock", "ipopt-solve-time", *SPEED_BLOCKS, "compile-check")


# ----------------------------------------------------------------------------------------------------------------
# Records
# ----------------------------------------------------------------------------------------------------------------
class Records:
    """The committed records under one results folder, each source read once."""

    def __init__(self, results_dir: str, mixed_commits: bool = False):
        if not os.path.isdir(results_dir):
            raise ConfigError(f"--results-dir {results_dir} is not a folder")
        self.dir, self.mixed_commits = results_dir, mixed_commits
        self._cache = {}

    def path(self, *parts) -> str:
        return os.path.join(self.dir, *parts)

    def _once(self, key, make):
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    def sweep_records(self, experiment: str) -> List[dict]:
        def load():
            try:
                report = grid_tables.Report(experiment=experiment, results_dir=self.dir)
                return grid_tables.load_records(experiment, report)
            except ConfigError as exc:
                raise ConfigError(str(exc)) from None

        return self._once(("sweep", experiment), load)

    def sweep_rows(self, experiment: str) -> List[dict]:
        return self._once(
            ("rows", experiment), lambda: grid_tables.aggregate(experiment, self.sweep_records(experiment))
        )

    def pooled(self) -> Dict[tuple, Dict[int, dict]]:
        """Every PPO run of the sweep folders, each run once (runs are shared between folders by name), keyed by
        condition (task, franka target, observation, velocity cap, beta) -> {seed: summary}."""

        def load():
            pool, names = {}, {}
            for experiment in sweep.GRIDS:
                if not os.path.isdir(self.path(experiment)):
                    continue
                for r in self.sweep_records(experiment):
                    c = r["cfg"]
                    key = (c["task"], c.get("franka_target"), c["obs"], c["velocity_cap"], c["beta"])
                    seeds = pool.setdefault(key, {})
                    if r["seed"] in seeds and names[(key, r["seed"])] != r["name"]:
                        raise ConfigError(
                            f"two runs for {key} seed {r['seed']}: {names[(key, r['seed'])]} and {r['name']}"
                        )
                    seeds[r["seed"]], names[(key, r["seed"])] = dict(r["summary"], stats=r["stats"]), r["name"]
            commits = commit_counts(pool)
            if len(commits) > 1 and not self.mixed_commits:
                raise ConfigError(
                    f"the grids' records come from {len(commits)} commits ({commit_text(commits)}); replace the older "
                    "ones, or give --mixed-commits"
                )
            return pool

        return self._once("pooled", load)

    def to_ipopt(self):
        def load():
            import to_ipopt

            if not os.path.exists(self.path("to_ipopt", "records.jsonl")):
                raise ConfigError(f"no records in {self.path('to_ipopt', 'records.jsonl')}; run `python to_ipopt.py`")
            try:
                records = to_ipopt.read_records(self.path("to_ipopt"))
            except ValueError as exc:  # a line being appended by a running `python to_ipopt.py`
                raise ConfigError(f"{self.path('to_ipopt', 'records.jsonl')}: {exc}") from None
            with open(self.path("to_ipopt", "config.json")) as f:
                config = json.load(f)
            return to_ipopt, records, to_ipopt.summarize(records), config

        return self._once("to_ipopt", load)

    def csv_rows(self, *parts) -> List[dict]:
        path = self.path(*parts)
        if not os.path.exists(path):
            raise ConfigError(f"no records in {path}")
        with open(path, newline="") as f:
            return list(csv.DictReader(f))

    def json(self, *parts) -> dict:
        path = self.path(*parts)
        if not os.path.exists(path):
            raise ConfigError(f"no records in {path}")
        with open(path) as f:
            return json.load(f)


GRID_FIGURES = {name_: grid.figure for name_, grid in sweep.GRIDS.items()}


def commit_counts(pool: Dict[tuple, Dict[int, dict]]) -> Dict[Optional[str], int]:
    """commit -> how many pooled runs it made (None: records made before they carried their commit)."""
    counts: Dict[Optional[str], int] = {}
    for seeds in pool.values():
        for summary in seeds.values():
            commit = (summary.get("provenance") or {}).get("commit")
            counts[commit] = counts.get(commit, 0) + 1
    return counts


def commit_text(counts: Dict[Optional[str], int]) -> str:
    return ", ".join(
        f"{n} run{'s' * (n != 1)} {'without a recorded commit' if c is None else f'at commit {c[:12]}'}"
        for c, n in sorted(counts.items(), key=lambda kv: (kv[0] is not None, kv[0] or ""))
    )


def provenance_block(rec: Records) -> str:
    """Which commit the grids' records (Figs. 2, 3, 4, 6) come from, and on which machines' numerics."""
    pool = rec.pooled()
    signatures: Dict[str, int] = {}
    for seeds in pool.values():
        for summary in seeds.values():
            signature = (summary.get("provenance") or {}).get("numerics") or "not recorded"
            signatures[signature] = signatures.get(signature, 0) + 1
    machines = "; ".join(f"{sig}: {n}" for sig, n in sorted(signatures.items()))
    return (
        f"**Records of Figs. 2, 3, 4 and 6**: {commit_text(commit_counts(pool))}; numerics signature (runs): "
        f"{machines}."
    )


# ----------------------------------------------------------------------------------------------------------------
# Section tables
# ----------------------------------------------------------------------------------------------------------------
def sweep_table(rec: Records, experiment: str, keep: Callable[[dict], bool] = lambda row: True) -> str:
    """`python analysis/grid_tables.py report <experiment>`'s table (results/<experiment>/table.md) for the rows
    kept, without its fixed footnote (RESULTS.md says once what best, final and ± mean)."""
    rows = [r for r in rec.sweep_rows(experiment) if keep(r)]
    lines = grid_tables.markdown_table(experiment, rows).splitlines()
    return "\n".join(line for line in lines if not line.startswith("Mean ± population std over seeds")) + "\n"


def release_block(rec: Records) -> str:
    """results/release/: the release's records as they come (one commit, the paper's five seeds), each grid's table
    with, per task and condition, the seeds meeting the rule at the headline and its 95 % interval."""
    lines = []
    for experiment in sweep.GRIDS:
        if not os.path.isdir(rec.path("release", experiment)):
            continue
        records = grid_tables.load_records(
            experiment, grid_tables.Report(experiment=experiment, results_dir=rec.path("release"))
        )
        commits = {(r["summary"].get("provenance") or {}).get("commit") for r in records}
        if len(commits) != 1 or None in commits:
            raise ConfigError(f"results/release/{experiment}: records of more than one commit, or of none")
        table = grid_tables.markdown_table(experiment, grid_tables.aggregate(experiment, records)).splitlines()
        lines.append(
            f"**{GRID_FIGURES[experiment]}**, {len(records)} records of one commit (each summary.json's provenance):\n"
        )
        lines += [line for line in table if not line.startswith("Mean ± population std over seeds")]
        groups: Dict[tuple, List[dict]] = {}
        for r in records:
            groups.setdefault((r["task"], r["condition"], r["beta"]), []).append(r)
        counts = [
            f"{name(t)} {c} β = {b:g}: {rule_tally([r['stats']['paper_cadence_best'] for r in rs])}"
            for (t, c, b), rs in sorted(groups.items())
        ]
        lines.append("\nSeeds meeting the rule at the paper-cadence best: " + "; ".join(counts) + ".")
    return "\n".join(lines) + "\n" if lines else "No release record yet.\n"


def flip_block(rec: Records) -> str:
    """results/flip/: the release's runs made again with a last-bit change, against the release (flip_rate.py)."""
    experiments = [e for e in sweep.GRIDS if os.path.isdir(rec.path("flip", e))]
    if not experiments:
        return "No rerun yet.\n"
    return "".join(
        flip_rate.flip_table(
            flip_rate.read_summaries(rec.path("release", e)), flip_rate.read_summaries(rec.path("flip", e))
        )
        for e in experiments
    )


def last_bits_block(rec: Records) -> str:
    """results/flip/last_bits/: each task's first iteration with one thread (threads1/) and two (threads2/)."""
    one, two = rec.path("flip", "last_bits", "threads1"), rec.path("flip", "last_bits", "threads2")
    if not (os.path.isdir(one) and os.path.isdir(two)):
        return "Not measured yet.\n"
    runs = [os.path.join(one, n) for n in sorted(os.listdir(one)) if os.path.isdir(os.path.join(one, n))]
    partings = [
        record_stays.first_parting(
            record_stays.read_rows(r), record_stays.read_rows(os.path.join(two, os.path.basename(r))), 0.0
        )
        for r in runs
        if os.path.isdir(os.path.join(two, os.path.basename(r)))
    ]
    columns = [p[1] for p in partings if p is not None]
    reading = ""
    if columns:
        first, count = max(((c, columns.count(c)) for c in set(columns)), key=lambda item: item[1])
        reading = (
            f"\nIn {count} of {len(partings)} tasks the first number to differ is `{first}`: that iteration's rollout "
            "statistics (the columns before it) are still identical, so the change enters through the update's "
            "arithmetic.\n"
        )
    return record_stays.stays_table(runs, two, 0.0) + reading


HUMANOID_RECORDS = ("beta", "no-velocity")  # the release figures with humanoid records (Figs. 2, 3)


def humanoid_stays_block(rec: Records) -> str:
    """results/release/humanoid_stays/: each humanoid record's first 20 iterations at the release commit."""
    reruns = rec.path("release", "humanoid_stays")
    if not os.path.isdir(reruns):
        return "Not rerun yet.\n"
    records = sorted(
        {
            os.path.join(rec.path(e), n)
            for e in HUMANOID_RECORDS
            for n in (os.listdir(rec.path(e)) if os.path.isdir(rec.path(e)) else ())
            if n.startswith("humanoid__") and (e == "beta" or "__no-velocity__" in n)  # Fig. 3's full side is Fig. 2's
        },
        key=os.path.basename,
    )
    return record_stays.stays_table(records, reruns, record_stays.RTOL)


PEER_CELLS = tuple((task, beta) for task in ("cartpole", "pendubot") for beta in (0.0, 1.0))  # the peer table's
PEER_SEEDS = (0, 1, 2)
PEERS = (("ppo_stabilize", ("release", "beta")), ("rsl_rl", ("peers", "rsl_rl")), ("sb3", ("peers", "sb3")))


def peer_summaries(rec: Records, parts) -> Dict[tuple, Dict[int, dict]]:
    """(task, beta) -> seed -> summary.json of one implementation's CPU-preset runs (full observation, no cap)."""
    found: Dict[tuple, Dict[int, dict]] = {}
    folder = rec.path(*parts)
    for summary in flip_rate.read_summaries(folder).values() if os.path.isdir(folder) else ():
        if summary.get("obs") == "full" and summary.get("velocity_cap") is None and summary["seed"] in PEER_SEEDS:
            found.setdefault((summary["task"], summary["beta"]), {})[summary["seed"]] = summary
    return found


def peer_reading(summaries: Dict[str, Dict[tuple, Dict[int, dict]]]) -> str:
    """Per beta, which implementations meet the rule in at least one seed of every task, of some, of none."""
    tasks = list(dict.fromkeys(task for task, _ in PEER_CELLS))
    sentences = []
    for beta in sorted({beta for _, beta in PEER_CELLS}):
        groups: Dict[str, List[str]] = {}
        for lib, _ in PEERS:
            met = [
                t for t in tasks if any(meets_rule(r["paper_cadence_best"]) for r in summaries[lib][(t, beta)].values())
            ]
            if met == tasks:
                where = "in at least one seed of every task"
            elif met:
                where = f"in at least one seed of {' and '.join(map(name, met))} only"
            else:
                where = "in no seed of any task"
            groups.setdefault(where, []).append(lib)
        said = [
            f"{', '.join(libs[:-1]) + ' and ' if len(libs) > 1 else ''}{libs[-1]} {where}"
            for where, libs in groups.items()
        ]
        sentences.append(f"At β = {beta:g}: {'; '.join(said)}.")
    return "Reading, where each PPO meets the rule at the paper-cadence best: " + " ".join(sentences)


def peers_block(rec: Records) -> str:
    """RESULTS.md's peer table (docs/peers.md): the project's PPO beside rsl_rl's and Stable-Baselines3's on the same
    registered tasks, the CPU preset's budget, scored by the same eq. 7 code; and their speed from one idle run each."""
    summaries = {lib: peer_summaries(rec, parts) for lib, parts in PEERS}
    lines = [
        "| task | β | PPO | seeds meeting the rule | dwell / success, paper-cadence best | dwell, last-10 median | "
        "dwell, test bank | seeds |",
        "|---|---|---|---|---|---|---|---|",
    ]
    missing = []
    for task, beta in PEER_CELLS:
        for lib, _ in PEERS:
            runs = summaries[lib].get((task, beta), {})
            if len(runs) < len(PEER_SEEDS):
                seeds = [s for s in PEER_SEEDS if s not in runs]
                missing.append(f"{lib} {name(task)} β = {beta:g} seed{'s' * (len(seeds) > 1)} {span(seeds)}")
            if not runs:
                continue
            best = [r["paper_cadence_best"] for r in runs.values()]
            pick = lambda key, field: [r[key][field] for r in runs.values()]  # noqa: E731
            dwell = ms(*grid_tables.mean_std(pick("paper_cadence_best", "dwell")), len(runs))
            success = ms(*grid_tables.mean_std(pick("paper_cadence_best", "success_rate")), len(runs))
            last = ms(*grid_tables.mean_std(pick("last10_median", "dwell")), len(runs))
            test = ms(*grid_tables.mean_std(pick("paper_cadence_best_test", "dwell")), len(runs))
            cells = [name(task), f"{beta:g}", lib, rule_tally(best), f"{dwell} s / {success}", f"{last} s"]
            lines.append("| " + " | ".join(cells + [f"{test} s", span(runs)]) + " |")
    lines += [
        "",
        f"Mean ± population std over the seeds named (of {span(PEER_SEEDS)}); the rule: {RULE_TEXT} at the "
        "paper-cadence best. ppo_stabilize: the release records (results/release/beta); rsl_rl, sb3: "
        "results/peers/.",
    ]
    if missing:
        lines.append(f"Not run yet: {'; '.join(missing)} (docs/peers.md gives the commands).")
    else:
        lines.append("\n" + peer_reading(summaries))
    speed_path = rec.path("peers", "speed", "speed.json")
    if os.path.exists(speed_path):
        with open(speed_path) as f:
            speed = json.load(f)
        per = "; ".join(
            f"{lib} {speed['median_steps_per_second'][lib]:,} ({speed['ratio_to_ppo_stabilize'][lib]:.2f}×)"
            for lib, _ in PEERS
        )
        lines.append(
            f"\nSpeed (`python benchmarks/peers/speed.py`: {speed['task']}, {speed['iterations']} iterations of "
            f"{speed['batch']:,} env steps each, {speed['threads']}; the median over iterations after the first): "
            f"env steps per second, and the ratio to ppo_stabilize.py: {per}. Machine: {speed['machine']}."
        )
    return "\n".join(lines) + "\n"


def main_job_block(rec: Records) -> str:
    """README's Quick start: how long the main job takes, alone on an idle machine (results/main_job/) and at one core
    per run beside other work (the release's Cartpole β = 0 records)."""
    alone = rec.json("main_job", "summary.json")
    folder = rec.path("release", "beta")
    summaries = flip_rate.read_summaries(folder) if os.path.isdir(folder) else {}
    release = [s["wall_s"] for n, s in summaries.items() if n.startswith("cartpole__beta0__capnone__full__cpu__s")]
    text = (
        f"Alone on an idle 2-core machine it took {alone['wall_s'] / 60:.1f} min ({alone['wall_s']:.0f} s; "
        "`results/main_job/`, the command below with its defaults, both cores)"
    )
    if release:
        lo, hi = min(release), max(release)
        text += (
            f"; at one core per run with the other core busy, the release's {len(release)} Cartpole seeds took "
            f"{lo / 60:.1f}-{hi / 60:.1f} min ({lo:.0f}-{hi:.0f} s, `results/release/beta`)"
        )
    return text + ".\n"


def per_seed_table(rec: Records) -> str:
    """Fig. 2 at beta = 0, one cell per task and seed: best dwell / best success, pooled over the sweep folders."""
    pool = rec.pooled()
    seeds = sorted(
        {
            s
            for (task, target, obs, cap, beta), runs in pool.items()
            if obs == "full" and cap is None and beta == 0.0 and target in (None, "full")
            for s in runs
        }
    )
    head = ["task"] + [f"seed {s}" for s in seeds]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task in ppo_stabilize.TASKS:
        runs = pool.get((task, "full" if task == "franka" else None, "full", None, 0.0))
        if not runs:
            continue
        cells = [
            f"{headline(runs[s])['dwell']:.2f} / {headline(runs[s])['success_rate']:.3f}" if s in runs else "—"
            for s in seeds
        ]
        lines.append("| " + " | ".join([task] + cells) + " |")
    return "\n".join(lines) + "\n\nPaper-cadence best of each run: dwell (s) / success; — not run.\n"


def to_ipopt_table(rec: Records) -> str:
    """`python to_ipopt.py --report-only`'s dwell tables (results/to_ipopt/table.md), per plant."""
    to_ipopt, _, summary, _ = rec.to_ipopt()
    parts = []
    for task, rows in summary.items():
        text = to_ipopt.format_table({task: rows})
        parts.append(text.split(f"### {task}: mean IPOPT iterations")[0].strip("\n"))
    return "\n\n".join(parts) + "\n"


def probe_table(rec: Records, *parts) -> str:
    """probe_critic.py's Table 2 (table2.md) from its table2.csv: the same columns and number formats."""
    lines = [
        "| run | seed | best dwell (s) | mean G_t | mean abs(min_t G_t) | value MSE | advantage std | KL | "
        "checkpoints probed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rec.csv_rows(*parts, "table2.csv"):
        v = {
            k: float(r[k])
            for k in (
                "best_dwell",
                "mean_return_target",
                "mean_abs_min_return_target",
                "value_loss",
                "advantage_std",
                "kl",
            )
        }
        lines.append(
            f"| {r['run']} | {r['seed']} | {v['best_dwell']:.3f} | {v['mean_return_target']:.4g} | "
            f"{v['mean_abs_min_return_target']:.4g} | {v['value_loss']:.4g} | {v['advantage_std']:.4g} | "
            f"{v['kl']:.3g} | {r['checkpoints']} |"
        )
    return "\n".join(lines) + "\n"


def collect_table(rec: Records, folder: str, **filters) -> str:
    """`python analysis/grid_tables.py collect`'s table (the physics folders' table.md) of the records in one
    folder; nothing is copied or written."""
    if not os.path.isdir(rec.path(folder)):
        raise ConfigError(f"no records in {rec.path(folder)}")
    with tempfile.TemporaryDirectory() as tmp:  # collect_runs copies records into out: a scratch folder
        args = grid_tables.Collect(runs_dir=(rec.path(folder),), out=tmp, **filters)
        return grid_tables.collect_table(grid_tables.collect_runs(args))[1]


def ipopt_solve_time_table(rec: Records) -> str:
    """benchmarks/ipopt_solve_time.py --report of results/speed/ipopt_solve_time.jsonl (docs/to_ipopt.md, Speed)."""
    path = rec.path(os.path.join("speed", "ipopt_solve_time.jsonl"))
    if not os.path.isfile(path):
        raise ConfigError(f"no records in {path}")
    from benchmarks import ipopt_solve_time  # imports to_ipopt (CasADi): only when this table is asked for

    return ipopt_solve_time.report(path) + "\n"


def speed_table(rec: Records, before: str, after: str) -> str:
    """benchmarks/compare.py's before/after table of two benchmarks/throughput.py records (docs/ppo_stabilize.md,
    Speed)."""
    paths = [rec.path(os.path.join("speed", name)) for name in (before, after)]
    for path in paths:
        if not os.path.isfile(path):
            raise ConfigError(f"no records in {path}")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        compare.main(*paths)
    return out.getvalue()


# ----------------------------------------------------------------------------------------------------------------
# Verdict table: the paper's claims, the judgment (hand-written, here only) and key numbers computed from records
# ----------------------------------------------------------------------------------------------------------------
def headline(summary: dict) -> dict:
    """A pooled run's headline statistic: its paper-cadence best."""
    return summary["stats"]["paper_cadence_best"]


def span(seeds) -> str:
    return " ".join(str(s) for s in sorted(seeds))


def ms(mean: float, std: float, n: int = 2) -> str:
    """mean ± std as the section tables write it; one seed: the value alone."""
    return f"{mean:.2f}" if n == 1 else grid_tables.mean_pm_std(mean, std)


def minus(text: str) -> str:
    return text.replace("-", "−")


PAPER = grid_tables.PAPER_TEXT[("beta", "full", 0.0)]  # (success, dwell s) at beta = 0, the paper's Section 5 text
NAMES = {"double_cartpole": "double cart"}


def name(task: str) -> str:
    return NAMES.get(task, task)


TABLE2_PAPER = {  # Table 2 (seed 42): mean |min G| and value MSE, beta = 1, raw vs capped
    "pendubot": ("3.0·10⁶ vs 1150", "2.65·10⁷ vs 1040", 0.018, 5.72),
    "franka": ("1910 vs 187", "1090 vs 149", 0.008, 9.46),
}


def probe_numbers(rec):
    rows = {r["run"]: r for r in rec.csv_rows("probe", "table2.csv")}
    parts, seeds = [], set()
    for task, label in (("pendubot", "pendubot"), ("franka", "franka (full)")):
        raw, capped = rows[f"{label} beta=1 raw"], rows[f"{label} beta=1 capped c=4"]
        seeds |= {raw["seed"], capped["seed"]}
        g = lambda r, k: f"{float(r[k]):.4g}"  # noqa: E731  (probe_critic.py's format)
        paper_min, paper_mse = TABLE2_PAPER[task][:2]
        parts.append(
            f"{task} β = 1, raw vs capped: mean \\|min Ĝ\\| {g(raw, 'mean_abs_min_return_target')} vs "
            f"{g(capped, 'mean_abs_min_return_target')} (paper {paper_min}), value MSE "
            f"{g(raw, 'value_loss')} vs {g(capped, 'value_loss')} (paper {paper_mse})"
        )
    return "; ".join(parts), span(int(s) for s in seeds)


def sci(x: float) -> str:
    exponent = int(math.floor(math.log10(x)))
    digits = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
    return f"{x / 10**exponent:.1f}·10{str(exponent).translate(digits)}"


def hessian_numbers(rec):
    to_ipopt, records, summary, _ = rec.to_ipopt()
    valid = [r for r in records if to_ipopt.is_valid(r)]
    dims = [r["kernel_intersection_dim"] for r in valid if "kernel_intersection_dim" in r]
    parts = []
    for task in summary:
        conds = {
            b: np.median(
                [
                    r["reduced_hessian_condition"]
                    for r in valid
                    if r["task"] == task and r["beta"] == b and "reduced_hessian_condition" in r
                ]
            )
            for b in (0.0, 1.0)
        }
        parts.append(f"{task} {sci(conds[0.0])} (β = 1: {sci(conds[1.0])})")
    return (
        f"max dim(ker H_f ∩ ker J) over the {len(dims)} valid solves: {max(dims)}; median cond(ZᵀH_fZ) at "
        f"β = 0: " + ", ".join(parts),
        "the Fig. 1 solves",
    )


def toy_numbers(rec):
    pair = rec.json("toy", "double_integrator_s0.json")
    chain = rec.json("toy", "chain_table.json")["rows"]
    full = {
        d: [r for r in chain if r["order"] == d and r["obs_order"] == d] for d in sorted({r["order"] for r in chain})
    }
    partial = [r for r in chain if r["obs_order"] < r["order"]]
    chains = ", ".join(f"d = {d} {sum(r['stabilizes'] for r in rs)}/{len(rs)}" for d, rs in full.items())
    text = (
        f"return with (q, v) {minus(format(pair['full']['discounted_return'], '.3f'))} vs optimal "
        f"{minus(format(pair['optimal']['discounted_return'], '.3f'))}, with q only "
        f"{minus(format(pair['q_only']['discounted_return'], '.0f'))} "
        f"(stabilized {pair['full']['stabilized_fraction']:.3f} vs {pair['q_only']['stabilized_fraction']:.3f}); "
        f"q-only residual {pair['q_only']['residual_measured_over_predicted']:.2f} × the 4·Var(v \\| q) bound; "
        f"chains, full state: {chains} seeds; partial observations {sum(r['stabilizes'] for r in partial)}/"
        f"{len(partial)}"
    )
    seeds = span(sorted({r["seed"] for r in chain}))
    return text, f"{pair['config']['seed']} (chains {seeds})"


# ----------------------------------------------------------------------------------------------------------------
# Paired comparisons and the reproduction rule (docs/ppo_stabilize.md, Reported statistics)
# ----------------------------------------------------------------------------------------------------------------
BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, LEVEL = 10_000, 0, 0.95


def sign_test_p(wins: int, losses: int) -> float:
    """Two-sided exact sign test of wins against losses, ties left out (scipy.stats.binomtest, p = 1/2)."""
    n = wins + losses
    return 1.0 if n == 0 else float(scipy.stats.binomtest(wins, n, 0.5).pvalue)


def bootstrap_interval(differences, level: float = LEVEL) -> Tuple[float, float]:
    """Percentile bootstrap interval of the mean paired difference (scipy.stats.bootstrap, fixed resampling seed);
    one difference, or all equal, is its own interval."""
    d = np.asarray(differences, dtype=float)
    if len(d) < 2 or np.all(d == d[0]):
        return float(d.mean()), float(d.mean())
    result = scipy.stats.bootstrap(
        (d,),
        np.mean,
        confidence_level=level,
        n_resamples=BOOTSTRAP_RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(BOOTSTRAP_SEED),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def proportion_interval(k: int, n: int, level: float = LEVEL) -> Tuple[float, float]:
    """The exact (Clopper-Pearson) interval of the proportion of seeds meeting the rule, k of n
    (scipy.stats.binomtest(...).proportion_ci)."""
    ci = scipy.stats.binomtest(k, n).proportion_ci(confidence_level=level, method="exact")
    return float(ci.low), float(ci.high)


def k_of_n(k: int, n: int) -> str:
    """'k of n [lo, hi]': the count and its 95 % interval of the proportion."""
    lo, hi = proportion_interval(k, n)
    return f"{k} of {n} [{lo:.2f}, {hi:.2f}]"


def paired(a: Dict[int, float], b: Dict[int, float]) -> dict:
    """a against b over the seeds (or starts) both have: the mean difference, its 95 % bootstrap interval, how many
    are up and down (ties count in neither) of n, and the sign test's p."""
    keys = sorted(set(a) & set(b))
    if not keys:
        raise ConfigError("a paired comparison with no seed in common")
    d = [a[k] - b[k] for k in keys]
    wins, losses = sum(x > 0 for x in d), sum(x < 0 for x in d)
    lo, hi = bootstrap_interval(d)
    return dict(mean=float(np.mean(d)), lo=lo, hi=hi, up=wins, down=losses, n=len(d), p=sign_test_p(wins, losses))


def paired_brief(a: Dict[int, float], b: Dict[int, float], unit: str = "s") -> str:
    """paired(a, b) in one phrase: 'mean difference [95 % bootstrap interval], w up / l down of n, p = sign test'."""
    x = paired(a, b)
    return (
        f"{x['mean']:+.2f} {unit} [{x['lo']:+.2f}, {x['hi']:+.2f}], {x['up']} up / {x['down']} down of {x['n']}, "
        f"p = {x['p']:.2g}"
    ).replace("-", "−")


@dataclass(frozen=True)
class Contrast:
    """One row of a claim's table of paired comparisons: `a` against `b` (seed or start -> value)."""

    row: str  # the task, or the plant and guess
    comparison: str  # e.g. "β = 0.01 against β = 0"
    a: Dict[int, float]
    b: Dict[int, float]
    unit: str = "s"


def contrast_table(contrasts) -> str:
    """A claim's paired comparisons, one row per task and β or condition."""
    lines = ["| task | comparison | mean difference | 95 % interval | up / down of n | sign test p |"]
    lines.append("|---|---|---|---|---|---|")
    for c in contrasts:
        x = paired(c.a, c.b)
        numbers = [f"{x['mean']:+.2f} {c.unit}", f"[{x['lo']:+.2f}, {x['hi']:+.2f}]"]
        numbers += [f"{x['up']} / {x['down']} of {x['n']}", f"{x['p']:.2g}"]
        lines.append("| " + " | ".join([c.row, c.comparison, *(n.replace("-", "−") for n in numbers)]) + " |")
    return "\n".join(lines) + "\n"


def rule_tally(items: List[Optional[dict]]) -> str:
    """'k of n [lo, hi]': how many of these statistics meet the reproduction rule, with the 95 % interval."""
    return k_of_n(sum(meets_rule(e) for e in items), len(items))


RULE_TEXT = f"success ≥ {RULE_SUCCESS:g} and dwell ≥ {RULE_DWELL:g} s"


def long_runs_of(rec: Records, select: Callable[[dict], bool]) -> List[dict]:
    """results/long/<run>/ (analysis/long_runs.py read_run) whose config `select` takes, with their statistics."""
    folder = rec.path("long")
    if not os.path.isdir(folder):
        raise ConfigError(f"no records in {folder}")
    runs = []
    for name_ in sorted(os.listdir(folder)):
        if os.path.isfile(os.path.join(folder, name_, "config.json")):
            run = long_runs.read_run(os.path.join(folder, name_))
            if select(run["cfg"]):
                run["stats"] = run_statistics(run["evals"])
                run["test"] = (run["summary"] or {}).get("best_test")
                run["final_test"] = (run["summary"] or {}).get("final_test")
                runs.append(run)
    if not runs:
        raise ConfigError(f"no cpu-long run in {folder} for this verdict")
    return runs


def dwell_ms(items: List[Optional[dict]]) -> str:
    values = [e["dwell"] for e in items if e is not None]
    return ms(*grid_tables.mean_std(values), len(values)) if values else "-"


def long_tally(runs: List[dict]) -> str:
    """How many seeds meet the rule on each statistic, and where the runs stand."""
    standings = {}
    for r in runs:
        standings[long_runs.standing(r)] = standings.get(long_runs.standing(r), 0) + 1
    return (
        f"{rule_tally([r['stats']['paper_cadence_best'] for r in runs])} seeds at the paper-cadence best, "
        f"{rule_tally([r['test'] for r in runs])} with best.pt on the test bank, "
        f"{rule_tally([r['stats']['last10_median'] for r in runs])} on the last-10 median, "
        f"{rule_tally([r['final_test'] for r in runs])} with the last checkpoint on the test bank "
        f"({', '.join(f'{k}: {v}' for k, v in sorted(standings.items()))})"
    )


def long_dwells(runs: List[dict]) -> str:
    """Mean ± std over seeds of the dwell of each statistic."""
    return (
        f"paper-cadence best {dwell_ms([r['stats']['paper_cadence_best'] for r in runs])}, "
        f"last-10 median {dwell_ms([r['stats']['last10_median'] for r in runs])}, "
        f"test bank {dwell_ms([r['test'] for r in runs])} s"
    )


def is_long_beta0(cfg: dict) -> bool:
    return cfg["task"] in HARD_TASKS and cfg["beta"] == 0 and cfg["obs"] == "full"


def holds(run: dict, rec: Records) -> Optional[bool]:
    """Does a long run hold the set? A run its stopping rule ended (the stop read its own last-10 median): the median
    over the fixed window past the stop meets the rule on both banks (analysis/hold_window.py; None while its window
    is not measured). Any other run: its last-10 median meets the rule, and so does its last checkpoint on the test
    bank."""
    if not (run["summary"] or {}).get("stop_rule_met"):
        return meets_rule(run["stats"]["last10_median"]) and meets_rule(run["final_test"])
    s = complete_window(rec, run)
    return None if s is None else meets_rule(s["selection_median"]) and meets_rule(s["test_median"])


def complete_window(rec: Records, run: dict) -> Optional[dict]:
    """hold_window.window_statistics of the run's window past its stop in results/long/hold_window/, None unless
    that window is saved and complete."""
    folder = rec.path("long", "hold_window", run["name"])
    if not os.path.isfile(os.path.join(folder, "window.json")):
        return None
    s = hold_window.window_statistics(folder)
    return s if s["complete"] else None


def window_reading(rec: Records, runs: List[dict]) -> str:
    """The hold past the stop (analysis/hold_window.py): how many seeds' windows meet the rule, on the selection bank
    and on the test bank, over the complete windows saved in results/long/hold_window/."""
    stats = [s for s in (complete_window(rec, r) for r in runs) if s is not None]
    if not stats:
        return f"the hold past the stop is measured for none of its {len(runs)} seeds"
    held = sum(meets_rule(s["selection_median"]) and meets_rule(s["test_median"]) for s in stats)
    measured = "" if len(stats) == len(runs) else f" measured (of {len(runs)})"
    return (
        f"over {stats[0]['window']} iterations past the stop it holds the set (the window's median, on both banks) "
        f"in {held} of {len(stats)} seeds{measured}"
    )


def held_word(runs: List[dict], rec: Records) -> str:
    """yes: every seed holds the set (holds); partly: some do; reaches the set, not held: none does, some at the
    paper-cadence best; no: none at either. A seed whose hold is not measured yet counts as not held."""
    hold = [holds(r, rec) for r in runs]
    held = sum(h is True for h in hold)
    reached = sum(meets_rule(r["stats"]["paper_cadence_best"]) for r in runs)
    if held:
        return "yes" if held == len(runs) else "partly"
    if reached and None in hold:
        return "reaches the set, hold not measured yet" if hold.count(None) == len(runs) else "reaches the set"
    return "reaches the set, not held" if reached else "no"


def long_beta0_verdict(rec):
    parts = []
    for task in HARD_TASKS:
        runs = long_runs_of(rec, lambda c, t=task: is_long_beta0(c) and c["task"] == t)
        parts.append(f"**{name(task)}: {held_word(runs, rec)}**: {long_tally(runs)}")
    return "; ".join(parts) + f" (rule: {RULE_TEXT})"


def long_beta0_numbers(rec):
    parts, seeds = [], []
    for task in HARD_TASKS:
        runs = long_runs_of(rec, lambda c, t=task: is_long_beta0(c) and c["task"] == t)
        window, swing = window_dwell(rec, runs), swing_up_reading(rec, task)
        extra = f"; median over the window past the stop {window}" * bool(window) + f"; {swing}" * bool(swing)
        parts.append(f"{name(task)}: {long_dwells(runs)}{extra} (paper {PAPER[task][1]:.2f} s)")
        seeds.append(f"{name(task)} {span(r['cfg']['seed'] for r in runs)}")
    return "dwell: " + "; ".join(parts), "; ".join(seeds)


def is_long_contrast(cfg: dict) -> bool:
    return cfg["task"] == "double_cartpole" and (cfg["beta"] != 0 or cfg["obs"] != "full")


def long_contrast_verdict(rec):
    base = {
        r["cfg"]["seed"]: r for r in long_runs_of(rec, lambda c: is_long_beta0(c) and c["task"] == "double_cartpole")
    }
    small = long_runs_of(rec, lambda c: is_long_contrast(c) and c["obs"] == "full")
    blind = long_runs_of(rec, lambda c: is_long_contrast(c) and c["obs"] != "full")
    stop_it = lambda runs: {r["cfg"]["seed"]: first_over_thresholds(r) for r in runs}  # noqa: E731
    base_runs = [base[r["cfg"]["seed"]] for r in small if r["cfg"]["seed"] in base]
    return (
        f"**β = 0.01: {long_tally(small)}**; paired with β = 0 by seed, the iteration of its first evaluation over "
        "the rule's thresholds (where the single-evaluation rule stopped both): "
        f"{paired_brief(stop_it(small), stop_it(base_runs), 'iterations')}; "
        f"{rule_met_pairing(small, base_runs)}{window_reading(rec, small)}; "
        f"**without velocities: {long_tally(blind)}**; against β = 0 with velocities, the last-10 median dwell at "
        f"the last iteration both runs of a seed reached: {paired_brief(*last10_at_common(blind, base))}"
    )


def rule_met_pairing(runs: List[dict], base_runs: List[dict]) -> str:
    """The iteration at which the stopping rule ended each run, paired by seed with its β = 0 run, over the seeds
    where both met it ('' where none did)."""

    def met(rs):
        return {
            r["cfg"]["seed"]: r["evals"][-1]["iteration"] for r in rs if long_runs.standing(r) == "stopping rule met"
        }

    mine, theirs = met(runs), met(base_runs)
    if not set(mine) & set(theirs):
        return ""
    return f"the iteration at which the stopping rule ended it: {paired_brief(mine, theirs, 'iterations')}; "


def last10_at_common(runs: List[dict], base: Dict[int, dict]) -> Tuple[Dict[int, float], Dict[int, float]]:
    """(seed -> last-10 median dwell of each run, the same of its seed's β = 0 run), both read at the last
    evaluation the shorter of the two reached: the same budget for both sides of each pair."""
    mine, theirs = {}, {}
    for r in runs:
        other = base.get(r["cfg"]["seed"])
        if other is None:
            continue
        common = min(r["evals"][-1]["iteration"], other["evals"][-1]["iteration"])
        for side, run in ((mine, r), (theirs, other)):
            side[r["cfg"]["seed"]] = median_of_last(
                [e for e in run["evals"] if e["iteration"] <= common], LAST_EVALUATIONS
            )["dwell"]
    return mine, theirs


def first_over_thresholds(run: dict) -> int:
    """The iteration of a long run's first evaluation over the rule's thresholds (where the single-evaluation
    rule stopped it; a continued run keeps it)."""
    over = [e["iteration"] for e in run["evals"] if meets_rule(e)]
    if not over:
        raise ConfigError(f"{long_runs.run_label(run['cfg'])}: no evaluation over the rule's thresholds")
    return over[0]


def long_contrast_numbers(rec):
    small = long_runs_of(rec, lambda c: is_long_contrast(c) and c["obs"] == "full")
    blind = long_runs_of(rec, lambda c: is_long_contrast(c) and c["obs"] != "full")
    paper = grid_tables.PAPER_TEXT[("no-velocity", "no-velocity", 0.0)]["double_cartpole"]
    return (
        f"dwell, β = 0.01: {long_dwells(small)}; no-velocity: {long_dwells(blind)} (paper, no-velocity: "
        f"{paper[0]:.3f} / {paper[1]:.3f} s)",
        f"double cart {span(sorted({r['cfg']['seed'] for r in small + blind}))}",
    )


def long_run_row(r: dict) -> str:
    cfg, st = r["cfg"], r["stats"]
    condition = long_runs.run_label(cfg).split(", ", 1)[1]
    return (
        f"| {name(cfg['task'])} | {cfg['seed']} | {condition} | {r['evals'][-1]['iteration'] + 1} / "
        f"{r['evals'][-1]['env_steps'] / 1e6:.0f}M | {long_runs.standing(r)} | "
        + " | ".join(long_runs.success_dwell(st[k]) for k in ("paper_cadence_best", "last10_median", "final"))
        + f" | {long_runs.success_dwell(st['best_all'])} | {long_runs.success_dwell(r['test'])} |"
    )


def long_runs_block(rec):
    """RESULTS' long-run table (one row per run: the statistics, the test bank, where it stands) and its reading."""
    runs = long_runs_of(rec, lambda c: True)
    lines = []
    contrasts = (
        ("β = 0", lambda c: is_long_beta0(c)),
        (
            "the double cart's contrasts, longer budget (each run's iterations and standing in its row)",
            is_long_contrast,
        ),
        ("Pendubot at β = 1, raw and capped, 1200 iterations", lambda c: c["task"] == "pendubot"),
    )
    for title, select in contrasts:
        lines += [
            f"**{title}**",
            "",
            "| task | seed | condition | iterations / env steps | standing | paper-cadence best | last-10 median | "
            "final | best of all | best.pt, test bank |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [long_run_row(r) for r in runs if select(r["cfg"])]
        lines.append("")
    if len(lines) - 5 * len(contrasts) != len(runs):
        raise ConfigError("a long run in no contrast of the long-run tables")
    del lines[-1]
    dc = [r for r in runs if is_long_beta0(r["cfg"]) and r["cfg"]["task"] == "double_cartpole"]
    lines += ["", f"Success / dwell (s); rule: {RULE_TEXT}. " + double_cart_reading(dc)]
    return "\n".join(lines) + "\n"


def double_cart_reading(dc: List[dict]) -> str:
    """Where the double cart's long runs at beta = 0 stand: those the single-evaluation rule stopped (their
    paper-cadence best is that evaluation), and those continued under the median rule."""
    span_of = lambda v: f"{min(v):.2f} s" if min(v) == max(v) else f"{min(v):.2f}-{max(v):.2f} s"  # noqa: E731
    stopped = [r for r in dc if long_runs.standing(r) == "stopped at one evaluation"]
    text = []
    if stopped:
        one = len(stopped) == 1
        they, their, seeds = ("it", "its", "seed ") if one else ("they", "their", "seeds ")
        seeds += ", ".join(str(r["cfg"]["seed"]) for r in stopped)
        text.append(
            f"The double cart {'run' if one else 'runs'} at β = 0 of {seeds} ended at the first evaluation over the "
            f"rule's thresholds (the single-evaluation rule {they} ran under), so {their} paper-cadence best is that "
            f"evaluation. The same {'checkpoint gives' if one else 'checkpoints give'} "
            f"{span_of([r['test']['dwell'] for r in stopped])} on the held-out test bank, and the median of {their} "
            f"last 10 evaluations is {span_of([r['stats']['last10_median']['dwell'] for r in stopped])}: "
            f"{they} {'reaches' if one else 'reach'} the set but the records do not show it held. Under the median "
            f"rule {'it is' if one else 'they are'} unfinished and {'continues' if one else 'continue'} "
            "(`python analysis/long_runs.py continue RUN`)."
        )
    for r in (r for r in dc if r not in stopped):
        last = r["evals"][-1]
        test = f"; best.pt on the test bank {long_runs.success_dwell(r['test'])}" if r["test"] else ""
        final_test = (r["summary"] or {}).get("final_test")
        test += f", its last checkpoint {long_runs.success_dwell(final_test)}" if final_test else ""
        text.append(
            f"Seed {r['cfg']['seed']}, continued under the median rule: {long_runs.standing(r)} at iteration "
            f"{last['iteration']} ({last['env_steps'] / 1e6:.0f}M steps), last-10 median (what the rule reads) "
            f"{long_runs.success_dwell(r['stats']['last10_median'])}{test}."
        )
    if any(long_runs.standing(r) == "stopping rule met" for r in dc):
        text.append(
            "The rule ends a run at the first evaluation where its last-10 median meets the thresholds, so that median "
            "sits near them; its last checkpoint on the held-out test bank is the figure not selected on, and a run "
            "holds the set where both meet the rule."
        )
    return " ".join(text)


HARD_TASKS = ("acrobot", "double_cartpole")  # the two that need a longer budget at beta = 0


# ----------------------------------------------------------------------------------------------------------------
# Assessments: each claim's verdict written from the records by the reproduction rule and paired comparisons
# ----------------------------------------------------------------------------------------------------------------
@dataclass
class Assessment:
    verdict: str  # README: the judgment with k of n, one line
    detail: str  # RESULTS: the same with the paired comparisons behind it
    key: str  # README: one number per task or side (mean ± std over n seeds, and the paper's)
    numbers: str  # RESULTS: the key numbers in full
    seeds: str  # which seeds (or starts) the numbers cover
    contrasts: tuple = ()  # RESULTS: the paired comparisons behind the verdict, a table row each (Contrast)


def verdict_word(k: int, n: int) -> str:
    """The reproduction rule's word for k of n seeds: yes (all), no (none), partly (some)."""
    return "yes" if k == n else ("no" if k == 0 else "partly")


def runs_at(rec: Records, task: str, beta: float, obs="full", cap=None, target=None) -> Dict[int, dict]:
    """seed -> pooled summary (with stats) of one condition, the paper's seeds only."""
    if task == "franka" and target is None:
        target = "full"
    runs = rec.pooled().get((task, target, obs, cap, beta), {})
    return {s: runs[s] for s in sorted(runs) if s in PAPER_SEEDS}


def dwells(runs: Dict[int, dict]) -> Dict[int, float]:
    return {s: headline(r)["dwell"] for s, r in runs.items()}


def tally(runs: Dict[int, dict]) -> Tuple[int, int, str]:
    """(k, n, text): seeds meeting the rule at the headline, with the test bank and last-10 median counts."""
    k = sum(meets_rule(headline(r)) for r in runs.values())
    tested = [r["stats"]["test"] for r in runs.values() if r["stats"]["test"]]
    last = sum(meets_rule(r["stats"]["last10_median"]) for r in runs.values())
    text = f"{k_of_n(k, len(runs))} at the paper-cadence best, {last} of {len(runs)} on the last-10 median"
    if tested:
        text += f", {sum(map(meets_rule, tested))} of {len(tested)} on the test bank"
    return k, len(runs), text


def dwell_cell(runs: Dict[int, dict]) -> str:
    values = list(dwells(runs).values())
    return f"{ms(*grid_tables.mean_std(values), len(values))} s"


def stabilizes(tasks) -> Callable[[Records], Assessment]:
    """Fig. 2 at β = 0: per task, how many seeds meet the rule."""

    def assess(rec):
        short, long_, key, seeds = [], [], [], []
        for task in tasks:
            runs = runs_at(rec, task, 0.0)
            k, n, text = tally(runs)
            note = " (one seed)" if n == 1 else ""
            if PAPER[task][0] < RULE_SUCCESS:
                note += f" (the paper's own success, {PAPER[task][0]:g}, is under the rule too)"
            short.append(f"{name(task)}: **{verdict_word(k, n)}**, {k} of {n}{note}")
            long_.append(f"{name(task)}: **{verdict_word(k, n)}**, {text}{note}")
            success = [headline(r)["success_rate"] for r in runs.values()]
            success = f"{success[0]:.2f}" if n == 1 else grid_tables.mean_pm_std(*grid_tables.mean_std(success))
            key.append(f"{name(task)} {dwell_cell(runs)} / {success} (paper {PAPER[task][1]:.2f} / {PAPER[task][0]:g})")
            seeds.append(f"{name(task)} {span(runs)}")
        rule = f" (rule: {RULE_TEXT})"
        head = "dwell / success: "
        return Assessment(
            "; ".join(short), "; ".join(long_) + rule, head + "; ".join(key), head + "; ".join(key), "; ".join(seeds)
        )

    return assess


README_BETAS = (0, 2, 4)  # positions in sweep.BETAS of README's key numbers over β: 0, 0.1, 10


def penalty_onset(rec: Records, task: str):
    """(dwell by seed at β = 0, the same at each β > 0, the smallest β from which every larger one has no paired
    seed above β = 0 and one or more below it; None: no such β)."""
    base = dwells(runs_at(rec, task, 0.0))
    per_beta = {b: dwells(runs_at(rec, task, b)) for b in sweep.BETAS[1:]}
    below_all = {  # no paired seed above its beta = 0 run, and at least one below it
        b: all(v[s] <= base[s] for s in set(v) & set(base)) and any(v[s] < base[s] for s in set(v) & set(base))
        for b, v in per_beta.items()
    }
    return base, per_beta, next((b for b in per_beta if all(below_all[c] for c in per_beta if c >= b)), None)


def hurts(tasks) -> Callable[[Records], Assessment]:
    """Fig. 2 over β: per task, each β against β = 0 paired by seed; the smallest β from which every larger one
    is below β = 0 in every seed; how many seeds are monotone (dwell never rises with β)."""

    def assess(rec):
        short, long_, key, short_key, seeds, contrasts = [], [], [], [], [], []
        for task in tasks:
            base, per_beta, start = penalty_onset(rec, task)
            n = {b: len(set(v) & set(base)) for b, v in per_beta.items()}
            everywhere = [s for s in base if all(s in v for v in per_beta.values())]
            monotone = sum(
                all(a >= b_ for a, b_ in zip(seq, seq[1:]))
                for seq in ([base[s]] + [per_beta[b][s] for b in per_beta] for s in everywhere)
            )
            lo, hi = min(n.values()), max(n.values())
            seeds_n = "one seed" if lo == hi == 1 else (f"{lo} seeds" if lo == hi else f"{lo}-{hi} seeds")
            where = f"from β = {start:g}" if start is not None else "at no β"
            short.append(f"{name(task)}: {where} ({seeds_n})")
            contrasts += [Contrast(name(task), f"β = {b:g} against β = 0", v, base) for b, v in per_beta.items()]
            long_.append(
                f"{name(task)}: no seed above β = 0, one or more below, {where}; dwell never rises with β in "
                f"{monotone} of {len(everywhere)} seeds run at every β"
            )
            cells = [ms(*grid_tables.mean_std(list(base.values())), len(base))]
            cells += [ms(*grid_tables.mean_std(list(v.values())), len(v)) for v in per_beta.values()]
            key.append(f"{name(task)} " + " / ".join(cells) + " s")
            ns = [len(base)] + [len(v) for v in per_beta.values()]
            ns = [ns[i] for i in README_BETAS]
            other = f" (n = {', '.join(map(str, ns))})" if len(set(ns)) > 1 else ""  # seed sets differ across β
            short_key.append(f"{name(task)} " + " / ".join(cells[i] for i in README_BETAS) + other)
            seeds.append(
                f"{name(task)} β = 0: {span(base)}; β > 0: " + ", ".join(f"{span(v)}" for v in per_beta.values())
            )
        head = "dwell at β = " + " / ".join(f"{b:g}" for b in sweep.BETAS) + ": "
        short_head = "dwell (s) at β = " + " / ".join(f"{sweep.BETAS[i]:g}" for i in README_BETAS) + ": "
        return Assessment(
            "no paired seed above β = 0, one or more below: " + "; ".join(short),
            "; ".join(long_),
            short_head + "; ".join(short_key),
            head + "; ".join(key),
            "; ".join(seeds),
            tuple(contrasts),
        )

    return assess


def capped_and_raw(rec: Records, task: str, beta: float) -> Tuple[Dict[int, float], Dict[int, float]]:
    """Fig. 4's two conditions at one β: seed -> headline dwell with e_v capped at c, the same uncapped."""
    return dwells(runs_at(rec, task, beta, cap=sweep.VELOCITY_CAP)), dwells(runs_at(rec, task, beta))


def capped_wins(rec: Records, task: str) -> List[Tuple[float, int, int]]:
    """(β, seeds where the capped run's dwell is above the raw one's, seeds paired) for each β > 0 run both ways."""
    wins = []
    for beta in sweep.BETAS[1:]:
        capped, raw = capped_and_raw(rec, task, beta)
        common = sorted(set(capped) & set(raw))
        if common:
            wins.append((beta, sum(capped[s] > raw[s] for s in common), len(common)))
    return wins


def capped_above_raw(rec: Records, task: str) -> List[Tuple[float, int]]:
    """(β, seeds paired) for each β > 0 at which the capped run's dwell is above the raw one's in every seed."""
    return [(beta, n) for beta, k, n in capped_wins(rec, task) if k == n]


def repairs(task: str) -> Callable[[Records], Assessment]:
    """Fig. 4: capped against raw at each β > 0, paired by seed."""

    def assess(rec):
        long_, key, seeds = [], [], []
        above = [f"{beta:g}" + (" (one seed)" if n == 1 else "") for beta, n in capped_above_raw(rec, task)]
        wins = [f"{beta:g}: {k} of {n}" for beta, k, n in capped_wins(rec, task)]
        for beta in sweep.BETAS[1:]:
            capped, raw = capped_and_raw(rec, task, beta)
            common = sorted(set(capped) & set(raw))
            if not common:
                continue
            long_.append(Contrast(name(task), f"capped against raw at β = {beta:g}", capped, raw))
            c, r = [capped[s] for s in common], [raw[s] for s in common]
            key.append(
                f"β = {beta:g}: {ms(*grid_tables.mean_std(c), len(c))} vs {ms(*grid_tables.mean_std(r), len(r))} "
                f"(n = {len(common)})"
            )
            seeds.append(f"β = {beta:g}: {span(common)}")
        verdict = (
            f"capped above raw in every seed at β = {', '.join(above)}"
            if above
            else "at no β capped above raw in every seed"
        ) + f" (seeds capped above raw, by β: {'; '.join(wins)})"
        return Assessment(
            verdict,
            verdict,
            "dwell, capped vs raw: " + "; ".join(key[1:3]) + " s",
            "dwell, capped vs raw: " + "; ".join(key) + " s",
            "; ".join(seeds),
            tuple(long_),
        )

    return assess


def below_in(a: Dict[int, float], b: Dict[int, float]) -> Tuple[int, int]:
    """(seeds where a is below b, seeds run in both)."""
    common = set(a) & set(b)
    return sum(a[s] < b[s] for s in common), len(common)


def needs_velocity(rec) -> Assessment:
    """Fig. 3: without against with velocities at β = 0, paired by seed."""
    short, long_, key, seeds = [], [], [], []
    for task in ppo_stabilize.TASKS:
        blind = dwells(runs_at(rec, task, 0.0, obs="no-velocity"))
        full = dwells(runs_at(rec, task, 0.0))
        common = sorted(set(blind) & set(full))
        if not common:
            continue
        lower = below_in(blind, full)[0]
        short.append(f"{name(task)} lower in {lower} of {len(common)}" + (" (one seed)" if len(common) == 1 else ""))
        long_.append(Contrast(name(task), "without against with velocities", blind, full))
        b, f = [blind[s] for s in common], [full[s] for s in common]
        other = f" (seeds {span(common)})" if common != sorted(full) else ""  # not Fig. 2's seed set at β = 0
        key.append(
            f"{name(task)} {ms(*grid_tables.mean_std(b), len(b))} vs {ms(*grid_tables.mean_std(f), len(f))}{other}"
        )
        seeds.append(f"{name(task)} {span(common)}")
    verdict = "dwell without velocities below with them: " + "; ".join(short)
    return Assessment(
        verdict,
        verdict,
        "dwell without vs with: " + "; ".join(key[:3]) + " s, ...",
        "dwell without vs with velocities: " + "; ".join(key) + " s",
        "; ".join(seeds),
        tuple(long_),
    )


def full_and_partial(rec: Records, beta: float) -> Tuple[Dict[int, float], Dict[int, float]]:
    """Fig. 6's two conditions at one β: seed -> headline dwell of Franka Full, the same of Franka Partial."""
    return tuple(dwells(runs_at(rec, "franka", beta, target=target)) for target in ("full", "partial"))


def completeness(rec) -> Assessment:
    """Fig. 6: Full against Partial at β = 0 and 10⁻³, paired by seed."""
    short, long_, key, seeds = [], [], [], []
    for beta in (0.0, 1e-3):
        full, partial = full_and_partial(rec, beta)
        common = sorted(set(full) & set(partial))
        higher = below_in(partial, full)[0]
        short.append(f"Full above Partial in {higher} of {len(common)} at β = {beta:g}")
        long_.append(Contrast("franka", f"Full against Partial at β = {beta:g}", full, partial))
        f, p_ = [full[s] for s in common], [partial[s] for s in common]
        key.append(f"β = {beta:g}: {ms(*grid_tables.mean_std(f), len(f))} vs {ms(*grid_tables.mean_std(p_), len(p_))}")
        seeds.append(f"β = {beta:g}: {span(common)}")
    beyond = []  # the grid's other betas, two or more paired seeds: reported beside the verdict, not in it
    for beta in (b for b in sweep.GRIDS["completeness"].betas if b not in (0.0, 1e-3)):
        full, partial = full_and_partial(rec, beta)
        if len(set(full) & set(partial)) >= 2:
            beyond.append(
                Contrast("franka", f"Full against Partial at β = {beta:g} (not in the verdict)", full, partial)
            )
    paper = grid_tables.PAPER_TEXT[("completeness", "Partial", 1e-3)]["franka"][1]
    k, n, text = tally(runs_at(rec, "franka", 1e-3, target="partial"))
    outside = "; the grid's other β, where two or more seeds pair, stand in the table, not in the verdict" * bool(
        beyond
    )
    return Assessment(
        "; ".join(short) + f"; Partial at β = 10⁻³ meets the rule in {k} of {n}",
        "; ".join(short) + f"; Partial at β = 10⁻³: {text}" + outside,
        "dwell, Full vs Partial: " + "; ".join(key) + f" s (paper: Partial {paper:g} s at β = 10⁻³)",
        "dwell, Full vs Partial: " + "; ".join(key) + f" s (paper: Partial {paper:g} s at β = 10⁻³)",
        "; ".join(seeds),
        tuple(long_ + beyond),
    )


def long_pendubot(rec) -> Assessment:
    runs = {
        cap: long_runs_of(rec, lambda c, x=cap: c["task"] == "pendubot" and c["velocity_cap"] == x)
        for cap in (None, 4.0)
    }
    short = "; ".join(
        f"{'capped' if c else 'raw'}: {rule_tally([r['stats']['paper_cadence_best'] for r in rs])}"
        for c, rs in runs.items()
    )
    long_ = "; ".join(f"{'capped' if c else 'raw'}: {long_tally(rs)}" for c, rs in runs.items())
    key = "; ".join(f"{'capped' if c else 'raw'} {long_dwells(rs)}" for c, rs in runs.items())
    paper = (
        f" (paper, seed 42 at β = 1: capped {TABLE2_PAPER['pendubot'][3]:g} s vs raw {TABLE2_PAPER['pendubot'][2]:g} s)"
    )
    k = sum(meets_rule(r["stats"]["paper_cadence_best"]) for rs in runs.values() for r in rs)
    seeds = span(sorted({r["cfg"]["seed"] for rs in runs.values() for r in rs}))
    word = "no" if k == 0 else "partly"
    return Assessment(
        f"**{word}**: seeds meeting the rule, {short}",
        f"**{word}**: {long_}",
        "dwell, paper-cadence best: "
        + "; ".join(
            f"{'capped' if c else 'raw'} {dwell_ms([r['stats']['paper_cadence_best'] for r in rs])}"
            for c, rs in runs.items()
        )
        + " s"
        + paper,
        "dwell: " + key + paper,
        f"pendubot {seeds}",
    )


def probe(rec) -> Assessment:
    numbers, seeds = probe_numbers(rec)
    words = (
        "**not seen**, one seed: the failed raw runs had stopped moving long before the probed checkpoints, so "
        "their return targets have no velocity tail"
    )
    return Assessment(words, words, numbers.split("; franka")[0], numbers, seeds)


def to_starts(records, task: str, beta: float, init: Optional[str], to_ipopt) -> Dict[int, float]:
    """start -> NLP dwell of one plant and β: of the given guess, or best over the guesses (init None); valid
    solves only."""
    out = {}
    for start in sorted({r["start"] for r in records if r["task"] == task}):
        group = [r for r in records if r["task"] == task and r["beta"] == beta and r["start"] == start]
        if init is None:
            chosen = to_ipopt.best_over_guesses(group)
        else:
            chosen = next((r for r in group if r["init"] == init and to_ipopt.is_valid(r)), None)
        if chosen is not None:
            out[start] = chosen["dwell_nlp_s"]
    return out


def trajectory_optimization(rec) -> Assessment:
    """Fig. 1 by guess: per plant, the cold-start hold guess and the best of guesses; β = 0.01 and the peak β each
    paired by start against β = 0; the β from which the best of guesses' dwell is 0 at every start."""
    to_ipopt, records, _, config = rec.to_ipopt()
    betas = config["betas"]
    short, long_, key, contrasts = [], [], [], []
    for task in config["tasks"]:
        for init, label in (("hold", "cold-start hold guess"), (None, "best of guesses")):
            base = to_starts(records, task, 0.0, init, to_ipopt)
            per_beta = {b: to_starts(records, task, b, init, to_ipopt) for b in betas[1:]}
            means = {b: float(np.mean(list(v.values()))) if v else float("nan") for b, v in per_beta.items()}
            peak = max(means, key=lambda b: -1 if math.isnan(means[b]) else means[b])
            zero_from = next(
                (b for b in betas[1:] if all(per_beta[c] and max(per_beta[c].values()) == 0 for c in betas if c >= b)),
                None,
            )
            zero = f"0 at every start from β = {zero_from:g}" if zero_from is not None else "above 0 at every β"
            long_.append(
                f"{task}, {label}: β = 0 {np.mean(list(base.values())):.2f} s, peak β = {peak:g} {means[peak]:.2f} s; "
                f"{zero}"
            )
            for b in dict.fromkeys((betas[1], peak)):
                contrasts.append(Contrast(f"{task}, {label}", f"β = {b:g} against β = 0 (by start)", per_beta[b], base))
            if init is None:
                small = per_beta[betas[1]]
                up = sum(small[s_] > base[s_] for s_ in set(small) & set(base))
                short.append(f"{task}: β = {betas[1]:g} above β = 0 in {up} of {len(set(small) & set(base))}; {zero}")
                key.append(f"{task} {np.mean(list(base.values())):.2f} s at β = 0, {means[peak]:.2f} at β = {peak:g}")
    paper = "paper: acrobot 1.41 s at 0, 3.2-3.4 s at moderate β; pendubot ≈ 0 at 0, 3.8 s near 2"
    n_starts = {t: len({r["start"] for r in records if r["task"] == t}) for t in config["tasks"]}
    planned = len(config["tasks"]) * len(config["betas"]) * len(config["inits"]) * config["bank_size"]
    return Assessment(
        "best of guesses, paired by start: " + "; ".join(short),
        "; ".join(long_) + " (a start counts where its solve is valid)",
        "NLP dwell, best of guesses: " + "; ".join(key) + f" ({paper})",
        "NLP dwell, best of guesses: " + "; ".join(key) + f" ({paper})",
        "; ".join(f"{t} {n} of {config['bank_size']} starts" for t, n in n_starts.items())
        + f" ({len(records)} of {planned} solves run, {sum(map(to_ipopt.is_valid, records))} valid)",
        tuple(contrasts),
    )


def hessian(rec) -> Assessment:
    """App. B: the kernel test's rank tolerance and how close the condition numbers come to it."""
    to_ipopt, records, summary, _ = rec.to_ipopt()
    rtol = next(
        p.default
        for p in __import__("inspect").signature(to_ipopt.nullspace_analysis).parameters.values()
        if p.name == "rtol"
    )
    numbers, seeds = hessian_numbers(rec)
    valid = [r for r in records if to_ipopt.is_valid(r) and r["beta"] == 0.0 and "reduced_hessian_condition" in r]
    worst = max(np.median([r["reduced_hessian_condition"] for r in valid if r["task"] == t]) for t in summary)
    factor = (1 / rtol) / worst
    dims = [r["kernel_intersection_dim"] for r in records if to_ipopt.is_valid(r) and "kernel_intersection_dim" in r]
    verdict = (
        f"**no exact nullspace at rank tolerance {rtol:g}** (singular values ≤ {rtol:g} × the largest count as "
        f"zero; max dim {max(dims)}): ill-conditioned; the largest median condition number at β = 0 is within a "
        f"factor {factor:.1f} of 1/{rtol:g}"
    )
    return Assessment(verdict, verdict, numbers, numbers, seeds)


def double_integrator(rec) -> Assessment:
    numbers, seeds = toy_numbers(rec)
    pair = rec.json("toy", "double_integrator_s0.json")
    chain = rec.json("toy", "chain_table.json")["rows"]
    orders = sorted({r["order"] for r in chain})
    full = {d: [r["stabilizes"] for r in chain if r["order"] == d and r["obs_order"] == d] for d in orders}
    partial = [r["stabilizes"] for r in chain if r["obs_order"] < r["order"]]
    word = "yes" if pair["full"]["stabilized_fraction"] > pair["q_only"]["stabilized_fraction"] else "no"
    verdict = (
        f"**{word}**, one seed; chains of d integrators, full state: "
        + ", ".join(f"d = {d} {sum(v)} of {len(v)} seeds" for d, v in full.items())
        + f"; partial observations {sum(partial)} of {len(partial)}"
    )
    return Assessment(verdict, verdict, numbers.split("; q-only")[0], numbers, seeds)


def short_tally(runs: List[dict], rec: Records) -> str:
    cadence = rule_tally([r["stats"]["paper_cadence_best"] for r in runs])
    hold = [holds(r, rec) for r in runs]
    unmeasured = sum(h is None for h in hold)
    later = f" ({unmeasured} not measured yet)" if unmeasured else ""
    return f"{cadence} at the paper-cadence best, {sum(h is True for h in hold)} of {len(runs)} held{later}"


def swing_up_reading(rec: Records, task: str) -> str:
    """Why a long run's dwell is short of the paper's: from results/long/hold_diagnosis/, over the β = 0 runs'
    replayed checkpoints, when trajectories first enter the set and how many are inside it at the episode's end."""
    path = rec.path("long", "hold_diagnosis", "hold_diagnosis.json")
    if not os.path.exists(path):
        return ""
    with open(path) as f:
        found = [d["diagnosis"] for d in json.load(f) if d["run"].startswith(f"{task}__beta0__")]
    if not found:
        return ""
    first, end = [d["first_entry_s"] for d in found], [100 * d["inside_at_end"] for d in found]
    return (
        f"first entry into the set after {min(first):.1f}-{max(first):.1f} s, inside it at the episode's end in "
        f"{min(end):.0f}-{max(end):.0f} % of trajectories ({len(found)} checkpoints, results/long/hold_diagnosis)"
    )


def window_dwell(rec: Records, runs: List[dict]) -> str:
    """The median dwell over each complete window past the stop (selection bank), mean ± std over the seeds."""
    dwell = [s["selection_median"]["dwell"] for s in (complete_window(rec, r) for r in runs) if s is not None]
    return ms(*grid_tables.mean_std(dwell), len(dwell)) + f" s ({len(dwell)} seeds)" if dwell else ""


def long_beta0_short(rec) -> Tuple[str, str]:
    verdict, key = [], []
    for task in HARD_TASKS:
        runs = long_runs_of(rec, lambda c, t=task: is_long_beta0(c) and c["task"] == t)
        verdict.append(f"{name(task)}: **{held_word(runs, rec)}**, {short_tally(runs, rec)}")
        window = window_dwell(rec, runs)
        window = f", past the stop {window}" if window else ""
        key.append(
            f"{name(task)} {dwell_ms([r['stats']['last10_median'] for r in runs])} s{window} (paper "
            f"{PAPER[task][1]:.2f})"
        )
    return "; ".join(verdict), "dwell, last-10 median: " + "; ".join(key)


def long_contrast_short(rec) -> Tuple[str, str]:
    small = long_runs_of(rec, lambda c: is_long_contrast(c) and c["obs"] == "full")
    blind = long_runs_of(rec, lambda c: is_long_contrast(c) and c["obs"] != "full")
    return (
        f"β = 0.01: {short_tally(small, rec)}; no velocities: {short_tally(blind, rec)}",
        f"dwell, last-10 median: β = 0.01 {dwell_ms([r['stats']['last10_median'] for r in small])} s; no "
        f"velocities {dwell_ms([r['stats']['last10_median'] for r in blind])} s",
    )


def long_assessment(verdict, numbers, short) -> Callable[[Records], Assessment]:
    def assess(rec):
        detail = verdict(rec)
        text, seeds = numbers(rec)
        word, key = short(rec)
        return Assessment(word, detail, key, text, seeds)

    return assess


@dataclass(frozen=True)
class Claim:
    claim: str  # the paper's claim
    assess: Callable[[Records], Assessment]  # its verdict and numbers, from the records
    figure: str  # PNG under results/


PENALTY_TASKS = (("cartpole", "pendubot", "acrobot"), ("franka", "quadcopter", "humanoid"), ("double_cartpole",))
CAP_TASKS = ("franka", "pendubot")  # Fig. 4's rows

VERDICTS = (
    Claim(
        "PPO with r0 alone stabilizes the task (Fig. 2, β = 0): Cartpole, Pendubot, Quadcopter",
        stabilizes(("cartpole", "pendubot", "quadcopter")),
        "results/beta/fig2_beta.png",
    ),
    Claim("... Humanoid, Franka Reach (Full)", stabilizes(("humanoid", "franka")), "results/beta/fig2_beta.png"),
    Claim(
        "... Acrobot, double cart pendulum (CPU budget)",
        stabilizes(("acrobot", "double_cartpole")),
        "results/beta/fig2_beta.png",
    ),
    Claim(
        "... Acrobot, double cart pendulum, longer budget (`--preset cpu-long`: 3·10⁸ steps or the stopping rule, "
        "unless continued further: each run's steps in the long-runs table)",
        long_assessment(long_beta0_verdict, long_beta0_numbers, long_beta0_short),
        "results/long/double_cartpole.png",
    ),
    Claim(
        "... the double cart with β = 0.01 (Fig. 2) or without velocities (Fig. 3), longer budget",
        long_assessment(long_contrast_verdict, long_contrast_numbers, long_contrast_short),
        "results/long/double_cartpole.png",
    ),
    Claim(
        "A velocity penalty hurts as β grows (Fig. 2): Cartpole, Pendubot, Acrobot",
        hurts(PENALTY_TASKS[0]),
        "results/beta/fig2_beta.png",
    ),
    Claim("... Franka, Quadcopter, Humanoid", hurts(PENALTY_TASKS[1]), "results/beta/fig2_beta.png"),
    Claim("... double cart pendulum", hurts(PENALTY_TASKS[2]), "results/beta/fig2_beta.png"),
    Claim(
        "Capping e_v at c = 4 repairs the penalty (Fig. 4, eq. 3): Franka",
        repairs(CAP_TASKS[0]),
        "results/cap/fig4_cap.png",
    ),
    Claim("... Pendubot", repairs(CAP_TASKS[1]), "results/cap/fig4_cap.png"),
    Claim(
        "... Pendubot at β = 1 with 3× the budget (1200 iterations, 9.2·10⁷ steps)",
        long_pendubot,
        "results/long/pendubot.png",
    ),
    Claim(
        "Uncapped, the critic regresses on heavy-tailed return targets (Table 2, Fig. 5)",
        probe,
        "results/probe/critic_surfaces.png",
    ),
    Claim("Velocity must be in the observation (Fig. 3)", needs_velocity, "results/no-velocity/fig3_no_velocity.png"),
    Claim(
        "The reward must cover every goal-relevant coordinate (Fig. 6, Franka Full vs Partial)",
        completeness,
        "results/completeness/fig6_completeness.png",
    ),
    Claim(
        "Trajectory optimization needs the velocity term, and too much of it hurts (Fig. 1)",
        trajectory_optimization,
        "results/to_ipopt/dwell_vs_beta.png",
    ),
    Claim(
        "Without the velocity term the reduced Hessian is singular (App. B)",
        hessian,
        "results/to_ipopt/dwell_vs_beta.png",
    ),
    Claim(
        "Double integrator: with (q, v) observed PPO stabilizes under −q², with q only it cannot (App. E)",
        double_integrator,
        "results/toy/double_integrator_s0.png",
    ),
)


def reading(*claims: str) -> Callable[[Records], str]:
    """A RESULTS reading: one bullet per claim (by its first words in VERDICTS), its detail from the records."""

    def block(rec):
        chosen = [next((c for c in VERDICTS if c.claim.startswith(x)), None) for x in claims]
        if None in chosen:
            raise ConfigError(f"reading: claim {claims[chosen.index(None)]!r} is not a row of VERDICTS")
        lines = []
        for c in chosen:
            a = c.assess(rec)
            pairs = " (its paired comparisons: the table under this claim in [Verdict](#verdict))" * bool(a.contrasts)
            lines.append(f"- {c.claim}: {a.detail}{pairs}")
        return "\n".join(lines) + "\n"

    return block


COVERAGE = (  # (grid, task, condition flags of the pooled key, label)
    *(("beta", t, dict(), "") for t in ppo_stabilize.TASKS),
    *(("no-velocity", t, dict(obs="no-velocity"), "no velocities") for t in ppo_stabilize.TASKS),
    *(("cap", t, dict(cap=sweep.VELOCITY_CAP), "capped, c = 4") for t in ("pendubot", "franka")),
    ("completeness", "franka", dict(target="partial"), "Partial"),
)


def coverage_table(rec: Records) -> str:
    """Which of the paper's seeds are recorded for each cell of the grids (Figs. 2, 3, 4, 6)."""
    betas = (0.0, 1e-3, *sweep.BETAS[1:])
    lines = [
        "| figure | task | condition | " + " | ".join(f"β = {b:g}" for b in betas) + " |",
        "|" + "---|" * (3 + len(betas)),
    ]
    figures = {"beta": "Fig. 2", "no-velocity": "Fig. 3", "cap": "Fig. 4", "completeness": "Fig. 6"}
    for grid, task, flags, label in COVERAGE:
        cells = []
        for b in betas:
            if (
                (grid == "no-velocity" and b != 0.0)
                or (grid != "completeness" and b == 1e-3)
                or (grid == "cap" and b == 0.0)  # the cap is inactive at beta = 0: the raw run
                or (grid == "completeness" and b not in sweep.GRIDS["completeness"].betas)
            ):
                cells.append("")
                continue
            runs = runs_at(rec, task, b, **flags)
            cells.append(span(runs) if runs else "—")
        lines.append(f"| {figures[grid]} | {name(task)} | {label or 'full observation'} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Seeds recorded of the paper's " + span(PAPER_SEEDS) + " (— none; blank: not a cell of that figure). "
        "A seed is shared between figures where the run is the same (β = 0 of Figs. 2, 4 and 6).",
    ]
    return "\n".join(lines) + "\n"


def task_clock_table(rec: Records) -> str:
    """README: each task's CPU-preset run (β = 0, full observation) as recorded: iterations, env steps and
    wall-clock, mean over the seeds recorded."""
    lines = ["| task | iterations | env steps | wall-clock per run | seeds |", "|---|---|---|---|---|"]
    for task in ppo_stabilize.TASKS:
        runs = {s: r for s, r in runs_at(rec, task, 0.0).items() if r["preset"] == "cpu"}
        if not runs:
            continue
        first = next(iter(runs.values()))
        minutes = np.mean([r["wall_s"] for r in runs.values()]) / 60
        lines.append(
            f"| {name(task)} | {first['iterations']} | {first['env_steps'] / 1e6:.1f}M | {minutes:.0f} min | "
            f"{span(runs)} |"
        )
    lines += [
        "",
        "As recorded (`summary.json`'s `wall_s`) on the 2-core x86_64 machines of this project, two runs at a time "
        "with one MuJoCo and one torch thread each; alone on both cores a run is faster.",
    ]
    return "\n".join(lines) + "\n"


README_CELL = 250  # README's verdict table: no cell longer than this


SUMMARY_NAMES = dict(
    acrobot="Acrobot", pendubot="Pendubot", cartpole="Cartpole", double_cartpole="the double cart",
    quadcopter="the Quadcopter", franka="Franka", humanoid="the Humanoid",
)  # fmt: skip


def listing(items: List[str], conjunction: str = "and") -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + f" {conjunction} " + items[-1]


def samples_of(task: str, preset: str) -> int:
    cfg = ppo_stabilize.resolve_config(ppo_stabilize.Args(task=task, preset=preset))
    return cfg["iterations"] * cfg["num_envs"] * cfg["num_steps"]


def findings(rec: Records) -> str:
    """README's summary: what was found, in words, from the same counts and paired comparisons as the verdict
    table (which gives the k of n behind each word)."""
    share = [samples_of(t, "cpu") / samples_of(t, "paper") for t in ppo_stabilize.TASKS]
    most, some, nots, later = [], [], [], []
    for task in ppo_stabilize.TASKS:
        k, n, _ = tally(runs_at(rec, task, 0.0))
        who = SUMMARY_NAMES[task]
        if k:
            (most if 2 * k > n else some).append(who)
        elif task not in HARD_TASKS:
            under = PAPER[task][0] < RULE_SUCCESS
            nots.append(who + (f" (its success rate is under {RULE_SUCCESS:g}, as the paper's is)" if under else ""))
        else:  # none at the CPU budget: what the longer one shows
            runs = long_runs_of(rec, lambda c, t=task: is_long_beta0(c) and c["task"] == t)
            word, stopped = held_word(runs, rec), any((r["summary"] or {}).get("stop_rule_met") for r in runs)
            if word == "no":
                nots.append(f"{who} (also not with a longer budget)")
            elif stopped:  # its stop is decided by the statistic "held" reads: the hold is read past the stop
                met = sum(meets_rule(r["stats"]["paper_cadence_best"]) for r in runs)
                later.append(
                    f"{who} meets the rule only with a longer budget ({met} of {len(runs)} seeds, each at the "
                    f"stop its stopping rule chose); {window_reading(rec, runs)}"
                )
            else:
                held = {"yes": ", and holds the set", "partly": ", and holds the set in some seeds"}
                later.append(f"{who} meets the rule only with a longer budget{held.get(word, ', without holding it')}")
    text = f"r0 alone stabilizes {listing(most)} in most seeds" + (f", {listing(some)} in some" if some else "")
    text += (f", but not {listing(nots, 'or')}" if nots else "") + "".join(f"; {x}" for x in later)
    onsets = {t: penalty_onset(rec, t)[2] for row in PENALTY_TASKS for t in row}  # the verdict table's tasks
    spared = [SUMMARY_NAMES[t] for t, b in onsets.items() if b is None]
    text += "; a velocity penalty lowers dwell" + (
        " from a task-dependent β on" if len(set(onsets.values())) > 1 else ""
    )
    text += f" (not in {listing(spared)})" if spared else ""
    blind = [
        (SUMMARY_NAMES[t], below_in(dwells(runs_at(rec, t, 0.0, obs="no-velocity")), dwells(runs_at(rec, t, 0.0))))
        for t in ppo_stabilize.TASKS
    ]
    exceptions = [who for who, (k, n) in blind if n and 2 * k <= n]
    text += ", and so does removing velocity from the observation"
    text += f" (not in most seeds of {listing(exceptions)})" if exceptions else ""
    cap = [(SUMMARY_NAMES[t], [f"{b:g}" for b, _ in capped_above_raw(rec, t)]) for t in CAP_TASKS]
    text += "; capping e_v raises dwell in every seed: " + ", ".join(
        f"{who}'s at β = {listing(betas)}" if betas else f"{who}'s at no β" for who, betas in cap
    )
    full = [below_in(p, f) for f, p in (full_and_partial(rec, b) for b in (0.0, 1e-3))]  # Partial below Full
    every = all(k == n for k, n in full)
    text += "; Franka's Full reward beats Partial " + (
        "in every seed" if every else " and ".join(f"in {k} of {n}" for k, n in full) + " seeds"
    )
    text += " at β = 0 and 10⁻³, the paper's values"
    long_share = [  # the longer budgets: each run's last evaluated env steps over the paper's samples
        r["evals"][-1]["env_steps"] / samples_of(r["cfg"]["task"], "paper")
        for r in long_runs_of(rec, lambda c: True)
        if r["evals"]
    ]
    return (
        f"**What was found**, at {100 * min(share):.1f}-{100 * max(share):.1f} % of the paper's samples (the longer "
        f"budgets up to {100 * max(long_share):.0f} %; the verdict table below says by how many seeds): {text}.\n"
    )


def verdict_table(rec: Records) -> str:
    """README's table: one line of verdict and one key number per claim; the detail is in RESULTS."""
    lines = ["| paper claim | reproduces here? | key number | figure |", "|---|---|---|---|"]
    for c in VERDICTS:
        a = c.assess(rec)
        cells = [c.claim, a.verdict, a.key, f"[{os.path.basename(c.figure)}]({c.figure})"]
        for cell_ in cells:
            if len(cell_) > README_CELL:
                raise ConfigError(f"README verdict cell over {README_CELL} characters: {cell_[:60]}...")
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Rule: a seed reproduces a claim of stabilization when its paper-cadence best has {RULE_TEXT}; k of n "
        "counts seeds (starts for Fig. 1). PPO dwell: mean ± population std over the paper's seeds recorded (a "
        "value without ± is one seed; n = k: the seeds behind a mean, where they differ within a cell or from a "
        "neighbouring row's). Detail, paired comparisons and per-seed figures: [RESULTS.md](RESULTS.md).",
    ]
    return "\n".join(lines) + "\n"


def verdict_detail_table(rec: Records) -> str:
    """RESULTS' verdicts: a table of each claim's verdict, then per claim its detail, key numbers and seeds, and its
    paired comparisons as a table with one row per task and β or condition."""
    lines = ["| paper claim | reproduces here? | figure |", "|---|---|---|"]
    assessed = [(c, c.assess(rec)) for c in VERDICTS]
    for c, a in assessed:
        lines.append(f"| {c.claim} | {a.verdict} | [{os.path.basename(c.figure)}]({c.figure}) |")
    lines += [
        "",
        f"Every word and number here is written by `python analysis/results_tables.py` from the records. Rule: a "
        f"seed reproduces a claim of stabilization when its paper-cadence best has {RULE_TEXT}; the test-bank and "
        "last-10 median counts stand beside it. Paired comparisons: seeds (or, for Fig. 1, starts) run in both "
        "conditions; the mean difference, a percentile bootstrap interval of it "
        f"({BOOTSTRAP_RESAMPLES} resamples), up / down of n (ties in neither) and a two-sided exact sign test.",
    ]
    for c, a in assessed:
        lines += ["", f"**{c.claim}** ([{os.path.basename(c.figure)}]({c.figure}))", ""]
        lines += [f"- Reproduces here? {a.detail}", f"- Key numbers: {a.numbers}", f"- Seeds: {a.seeds}"]
        if a.contrasts:
            lines += ["", contrast_table(a.contrasts).rstrip("\n")]
    return "\n".join(lines) + "\n"


def compile_check_block(rec: Records) -> str:
    """ppo_stabilize.py --compile True against eager, paired by seed, at beta = 0: the compiled runs
    (results/compile/beta/), the eager Fig. 2 records of the same seeds and, where run, the same eager command again
    beside the compiled runs (results/compile/eager/beta/: same numerics as the compiled runs)."""

    def records(*parts) -> List[dict]:
        try:
            return grid_tables.load_records("beta", grid_tables.Report(experiment="beta", results_dir=rec.path(*parts)))
        except ConfigError as exc:
            raise ConfigError(str(exc)) from None

    def by_seed(recs, task) -> Dict[int, dict]:
        return {r["seed"]: dict(r["summary"], stats=r["stats"]) for r in recs if r["task"] == task}

    compiled = records("compile")
    reruns = records("compile", "eager") if os.path.isdir(rec.path("compile", "eager", "beta")) else []
    lines = [
        "| task | seed | paper-cadence best dwell (s), success: eager record | eager rerun | compiled | "
        "last-10 median dwell (s): eager record | eager rerun | compiled |",
        "|---|---|---|---|---|---|---|---|",
    ]
    readings = []
    for task in sorted({r["task"] for r in compiled}):
        mine, again = by_seed(compiled, task), by_seed(reruns, task)
        eager = {s: r for s, r in runs_at(rec, task, 0.0).items() if s in mine}
        if not eager:
            raise ConfigError(f"no eager Fig. 2 run of {task} at beta = 0 for the compiled seeds {sorted(mine)}")
        for seed in sorted(eager):
            runs = (eager[seed], again.get(seed), mine[seed])
            best = [f"{headline(r)['dwell']:.2f}, {headline(r)['success_rate']:.3f}" if r else "-" for r in runs]
            last = [f"{r['stats']['last10_median']['dwell']:.2f}" if r else "-" for r in runs]
            lines.append(f"| {name(task)} | {seed} | " + " | ".join(best + last) + " |")
        paired = {s: mine[s] for s in eager}
        difference = paired_brief(dwells(paired), dwells(eager))
        readings.append(
            f"- {name(task)}: compiled − eager record, paper-cadence best dwell: {difference}; the rule met by "
            f"{sum(meets_rule(headline(r)) for r in eager.values())} of {len(eager)} eager records and "
            f"{sum(meets_rule(headline(r)) for r in paired.values())} of {len(paired)} compiled runs"
            + (
                f"; eager reruns: {sum(meets_rule(headline(r)) for r in again.values())} of {len(again)} "
                f"(seeds {' '.join(map(str, sorted(again)))})."
                if again
                else "."
            )
        )
    return "\n".join(lines + [""] + readings) + "\n"


# ----------------------------------------------------------------------------------------------------------------
# Blocks
# ----------------------------------------------------------------------------------------------------------------
BLOCKS: Dict[str, Callable[[Records], str]] = {
    "provenance": provenance_block,
    "release": release_block,
    "flip": flip_block,
    "last-bits": last_bits_block,
    "humanoid-stays": humanoid_stays_block,
    "verdict": verdict_table,
    "findings": findings,
    "verdict-detail": verdict_detail_table,
    "peers": peers_block,
    "main-job": main_job_block,
    "coverage": coverage_table,
    "task-clock": task_clock_table,
    "reading-fig2-beta0": reading("PPO with r0 alone", "... Humanoid", "... Acrobot, double cart pendulum (CPU"),
    "reading-fig2-beta": reading("A velocity penalty hurts", "... Franka, Quadcopter, Humanoid", "... double cart"),
    "reading-fig3": reading("Velocity must be in"),
    "reading-fig1": reading("Trajectory optimization", "Without the velocity term"),
    "reading-fig4": reading("Capping e_v", "... Pendubot", "... Pendubot at β = 1", "Uncapped, the critic"),
    "reading-fig6": reading("The reward must cover"),
    "reading-appe": reading("Double integrator"),
    "fig2-beta0": lambda rec: sweep_table(rec, "beta", lambda r: r["beta"] == 0.0),
    "fig2-beta0-seeds": per_seed_table,
    "long-runs": long_runs_block,
    "fig2-beta": lambda rec: sweep_table(rec, "beta", lambda r: r["beta"] > 0.0),
    "fig3": lambda rec: sweep_table(rec, "no-velocity"),
    "fig1": to_ipopt_table,
    "fig4": lambda rec: sweep_table(rec, "cap"),
    "table2": lambda rec: probe_table(rec, "probe"),
    "fig6": lambda rec: sweep_table(rec, "completeness"),
    "physics-speed-limit": lambda rec: collect_table(
        rec, os.path.join("physics", "speed_limit"), beta=None, any_cap=True
    ),
    "physics-speed-limit-probe": lambda rec: probe_table(rec, "physics", "speed_limit", "probe"),
    "physics-cart-damping": lambda rec: collect_table(rec, os.path.join("physics", "cart_damping"), obs="any"),
    "ipopt-solve-time": lambda rec: ipopt_solve_time_table(rec),
    "compile-check": compile_check_block,
    "speed-framework-overhead": lambda rec: speed_table(rec, "before.jsonl", "after.jsonl"),
    "speed-physics-call-run1": lambda rec: speed_table(rec, "round2/run1_before.jsonl", "round2/run1_after.jsonl"),
    "speed-physics-call-run2": lambda rec: speed_table(rec, "round2/run2_before.jsonl", "round2/run2_after.jsonl"),
}


def render(name: str, results_dir: str, rec: Optional[Records] = None) -> str:
    """One block's text (what goes between its markers, less the blank lines around it)."""
    if name not in BLOCKS:
        raise ConfigError(f"unknown block {name!r}; blocks: {', '.join(BLOCKS)}")
    return BLOCKS[name](rec or Records(results_dir))


def find_blocks(text: str, path: str) -> Dict[str, Tuple[int, int]]:
    """name -> (start, end) of the text between its BEGIN and END markers."""
    blocks, open_name, open_at = {}, None, 0
    for m in MARKER.finditer(text):
        kind, block = m.groups()
        if kind == "BEGIN":
            if open_name is not None:
                raise ConfigError(f"{path}: block {open_name!r} is not closed before {block!r} begins")
            if block in blocks:
                raise ConfigError(f"{path}: block {block!r} appears twice")
            open_name, open_at = block, m.end()
        else:
            if block != open_name:
                raise ConfigError(f"{path}: END of {block!r} without its BEGIN")
            blocks[block], open_name = (open_at, m.start()), None
    if open_name is not None:
        raise ConfigError(f"{path}: block {open_name!r} has no END marker")
    unknown = [b for b in blocks if b not in BLOCKS]
    if unknown:
        raise ConfigError(f"{path}: unknown block {unknown[0]!r}; blocks: {', '.join(BLOCKS)}")
    return blocks


def update(text: str, path: str, rendered: Dict[str, str]) -> Tuple[str, List[str], List[str]]:
    """(new text, blocks that differ, expected blocks missing from the file)."""
    blocks = find_blocks(text, path)
    expected = EXPECTED.get(os.path.basename(path))
    wanted = [b for b in BLOCKS if b not in HOMED_ELSEWHERE] if expected is None else expected
    missing = [b for b in wanted if b not in blocks]
    differ, out, at = [], [], 0
    for block, (start, end) in sorted(blocks.items(), key=lambda kv: kv[1]):
        new = "\n\n" + rendered[block].strip("\n") + "\n\n"
        if text[start:end] != new:
            differ.append(block)
        out += [text[at:start], new]
        at = end
    return "".join(out) + text[at:], differ, missing


def main(argv=None) -> int:
    args = parse_cli(Args, argv, description=__doc__.split("\n\n")[0])
    args.results_dir = os.path.join(ROOT, args.results_dir)
    args.files = tuple(os.path.join(ROOT, p) for p in args.files)
    try:
        rec = Records(args.results_dir, args.mixed_commits)
        if args.print is not None:
            for block in args.print:
                sys.stdout.write(render(block, args.results_dir, rec))
            return 0
        texts = {}
        for path in args.files:
            if not os.path.isfile(path):
                raise ConfigError(f"--files: {path} is not a file")
            with open(path) as f:
                texts[path] = f.read()
            find_blocks(texts[path], path)  # malformed markers: nothing is rendered or written
        rendered = {block: render(block, args.results_dir, rec) for block in BLOCKS}
        results = {path: update(text, path, rendered) for path, text in texts.items()}
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    problems = [
        f"{os.path.relpath(p, ROOT)}: block {b} differs from the records" for p, (_, d, _) in results.items() for b in d
    ]
    problems += [
        f"{os.path.relpath(p, ROOT)}: block {b} is missing (add its BEGIN/END markers)"
        for p, (_, _, m) in results.items()
        for b in m
    ]
    if args.check:
        for line in problems:
            print(line)
        if problems:
            print("run `python analysis/results_tables.py` to regenerate", file=sys.stderr)
            return 1
        print(f"{sum(len(find_blocks(t, p)) for p, t in texts.items())} generated blocks match the records")
        return 0
    for path, (new, differ, missing) in results.items():
        if new != texts[path]:
            with open(path, "w") as f:
                f.write(new)
        names = f": {', '.join(differ)}" if differ else ""
        print(
            f"{os.path.relpath(path, ROOT)}: {len(differ)} block(s) rewritten{names}"
            + (f"; missing (add markers): {', '.join(missing)}" if missing else "")
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
