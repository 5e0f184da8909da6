"""Whether a record made at an earlier commit may stay in the release: its first iterations, made again at the
release commit with the record's config (only `iterations` cut short), against the record's curves.csv at that
file's rounding (6 significant digits). A record may stay when every column agrees to --rtol at every iteration
both have; one that parts is made again whole. The humanoid's runs are the longest, so its records are the ones
worth checking. For two sets of runs of one config (one thread and two: `scripts/last_bits.sh`) the same report
says where a change that should touch only the last bits first shows, and how far it moves the numbers there.

  python analysis/record_stays.py rerun --records results/beta/humanoid__* --tree RELEASE --runs-dir runs/stays
  python analysis/record_stays.py report --records results/beta/humanoid__* --reruns runs/stays \
      --out runs/stays/table.md

RELEASE: a `git archive` of the release commit; `rerun` runs its ppo_stabilize.py once per record not yet rerun
(`--task --beta --velocity-cap --obs --seed` of the record, `--iterations 20`, one torch and one MuJoCo thread).
Records and reruns are paired by run name without its config hash (task, beta, cap, obs, preset, seed) and must
have the same value of every setting both configs carry, `iterations` aside. wall_s and sps are not compared (they
are time, not arithmetic).
"""

import csv
import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Annotated, Dict, List, Optional, Tuple, Union

import tyro

from stabilize_utils.cli import ConfigError, parse_cli, real_path, unwritable_reason
from stabilize_utils.records import compact_number, read_json

NOT_COMPARED = ("iteration", "wall_s", "sps")  # time, not arithmetic
ITERATIONS = 20  # the first iterations made again
RTOL = 1e-5  # curves.csv keeps 6 significant digits: at most 5e-6 of rounding


@dataclass
class Rerun:
    """Make each record's first iterations again with the ppo_stabilize.py of --tree, skipping those made."""

    records: Tuple[str, ...]
    """the committed records to check (folders with config.json and curves.csv)"""
    tree: str
    """the release: a `git archive` of its commit, whose ppo_stabilize.py makes the reruns"""
    runs_dir: str = "runs/stays"
    """the reruns' runs folder (--runs-dir of ppo_stabilize.py)"""
    iterations: int = ITERATIONS
    """iterations made again"""


@dataclass
class Report:
    """The table: per record, whether its rerun agrees with it, or where they first part."""

    records: Tuple[str, ...]
    """the committed records to check (folders with config.json and curves.csv)"""
    reruns: str
    """the runs folder of the reruns at the release commit (one folder per run with config.json and metrics.csv)"""
    rtol: float = RTOL
    """relative difference allowed (curves.csv keeps 6 significant digits: at most 5e-6 of rounding)"""
    out: Optional[str] = None
    """also write the table to this markdown file (None: print only)"""


Cli = Union[Annotated[Rerun, tyro.conf.subcommand("rerun")], Annotated[Report, tyro.conf.subcommand("report")]]


def point(name: str) -> str:
    """A run name without its trailing config hash: the grid point and seed it stands for."""
    return name.rsplit("__", 1)[0]


def read_rows(folder: str) -> Dict[int, dict]:
    """Each iteration's row of a run's metrics.csv, or else of a record's curves.csv."""
    for file in ("metrics.csv", "curves.csv"):
        path = os.path.join(folder, file)
        if os.path.isfile(path):
            with open(path) as f:
                return {int(r["iteration"]): r for r in csv.DictReader(f)}
    raise ConfigError(f"{folder}: no metrics.csv or curves.csv")


def read_config(folder: str) -> dict:
    cfg = read_json(os.path.join(folder, "config.json"))
    if cfg is None:
        raise ConfigError(f"{folder}: no config.json")
    return cfg


def rerun_argv(cfg: dict, iterations: int, runs_dir: str) -> List[str]:
    """The ppo_stabilize.py command line that makes a record's config again, cut to `iterations`."""
    argv = ["ppo_stabilize.py", "--task", cfg["task"], "--beta", f"{cfg['beta']:g}", "--obs", cfg["obs"]]
    if cfg.get("franka_target"):
        argv += ["--franka-target", cfg["franka_target"]]
    if cfg.get("velocity_cap") is not None:
        argv += ["--velocity-cap", f"{cfg['velocity_cap']:g}"]
    argv += ["--preset", cfg["preset"], "--seed", str(cfg["seed"]), "--iterations", str(iterations)]
    return argv + ["--runs-dir", runs_dir, "--sim-threads", "1", "--torch-threads", "1", "--no-progress"]


def finished_points(runs_dir: str) -> set:
    if not os.path.isdir(runs_dir):
        return set()
    return {point(n) for n in os.listdir(runs_dir) if os.path.isfile(os.path.join(runs_dir, n, "summary.json"))}


def rerun(args: Rerun):
    if not args.records:
        raise ConfigError("--records: give at least one record folder")
    tree, runs_dir = real_path(args.tree), real_path(args.runs_dir)
    if not os.path.isfile(os.path.join(tree, "ppo_stabilize.py")):
        raise ConfigError(f"--tree {args.tree}: no ppo_stabilize.py there")
    if args.iterations < 1:
        raise ConfigError(f"--iterations {args.iterations}: must be >= 1")
    configs = [(os.path.basename(os.path.normpath(r)), read_config(real_path(r))) for r in args.records]
    for name, cfg in configs:
        if point(name) in finished_points(runs_dir):
            print(f"made already: {name}")
            continue
        argv = rerun_argv(cfg, args.iterations, runs_dir)
        print(" ".join(["python"] + argv), flush=True)
        if subprocess.run([sys.executable] + argv, cwd=tree).returncode != 0:
            raise ConfigError(f"{name}: its rerun failed (its output is above)")


def compared_columns(record: Dict[int, dict], rerun: Dict[int, dict]) -> List[str]:
    first = min(set(record) & set(rerun))
    return [c for c in record[first] if c in rerun[first] and c not in NOT_COMPARED]


def relative_difference(a: str, b: str) -> float:
    """|a - b| / max(|a|, |b|) of two CSV cells (0 for two zeros; an empty cell, no evaluation there, counts 0)."""
    if a == "" or b == "":
        return 0.0
    x, y = float(a), float(b)
    return abs(x - y) / max(abs(x), abs(y)) if x != y else 0.0


def largest_difference(record: Dict[int, dict], rerun: Dict[int, dict], iteration: int):
    """(relative difference, column) of the column that differs most at one iteration."""
    return max(
        (relative_difference(record[iteration][c], rerun[iteration][c]), c) for c in compared_columns(record, rerun)
    )


def first_parting(record: Dict[int, dict], rerun: Dict[int, dict], rtol: float):
    """(iteration, column, record value, rerun value) of the first disagreement over the iterations both have and
    the columns both carry (an empty cell, e.g. an iteration without evaluation, is skipped), or None."""
    common = sorted(set(record) & set(rerun))
    for it in common:
        for column in compared_columns(record, rerun):
            if relative_difference(record[it][column], rerun[it][column]) > rtol:
                return it, column, record[it][column], rerun[it][column]
    return None


def stays_table(records: List[str], reruns_dir: str, rtol: float) -> str:
    """One row per record that has a rerun (pairs that agree, and where the others first part), then the records
    not rerun, the count, and the reruns' numerics signature."""
    reruns = {point(n): os.path.join(reruns_dir, n) for n in sorted(os.listdir(reruns_dir))}
    rows = [
        "| record | iterations compared | verdict | first parting: iteration, column (record vs rerun) "
        "| largest relative difference there |"
    ]
    rows.append("|---|---|---|---|---|")
    agree, missing, signatures = 0, [], set()
    added = set()  # settings the record's code did not write (added later, at their then implicit value)
    for folder in records:
        name = os.path.basename(os.path.normpath(folder))
        rerun = reruns.get(point(name))
        if rerun is None:
            missing.append(f"`{name}`")
            continue
        cfg, rerun_cfg = read_config(folder), read_config(rerun)
        differ = sorted(k for k in set(cfg) & set(rerun_cfg) if k != "iterations" and cfg[k] != rerun_cfg[k])
        if differ:
            raise ConfigError(f"{rerun}: its config differs from {folder}'s in {', '.join(differ)}")
        added.update(set(rerun_cfg) - set(cfg))
        summary = os.path.join(rerun, "summary.json")  # absent: "not recorded"
        numerics = ((read_json(summary) or {}).get("provenance") or {}).get("numerics")
        signatures.add(numerics or "not recorded")
        record_rows, rerun_rows = read_rows(folder), read_rows(rerun)
        common = sorted(set(record_rows) & set(rerun_rows))
        parting = first_parting(record_rows, rerun_rows, rtol) if common else None
        if not common:
            rows.append(f"| `{name}` | 0 | no common iteration | | |")
        elif parting is None:
            agree += 1
            rows.append(f"| `{name}` | {len(common)} | agrees | | |")
        else:
            it, column, a, b = parting
            largest = "{:.1e} (`{}`)".format(*largest_difference(record_rows, rerun_rows, it))
            values = f"{compact_number(a)} vs {compact_number(b)}"
            rows.append(f"| `{name}` | {len(common)} | parts | {it}, `{column}` ({values}) | {largest} |")
    checked = len(records) - len(missing)
    rows.append("")
    rows.append(f"{agree} of {checked} rerun records agree to rtol {rtol:g} at every compared iteration and column.")
    if missing:
        rows.append(f"Not rerun yet: {', '.join(missing)}.")
    if added:
        rows.append(f"Settings in the reruns' config that the records' code did not write: {', '.join(sorted(added))}.")
    if signatures:
        rows.append(f"Reruns: {'; '.join(sorted(signatures))}.")
    return "\n".join(rows) + "\n"


def report(args: Report):
    if not args.records:
        raise ConfigError("--records: give at least one record folder")
    if not args.rtol >= 0:
        raise ConfigError(f"--rtol {args.rtol}: must be >= 0")
    reruns = real_path(args.reruns)
    if not os.path.isdir(reruns):
        raise ConfigError(f"--reruns {args.reruns}: not a folder")
    table = stays_table([real_path(r) for r in args.records], reruns, args.rtol)
    out = real_path(args.out) if args.out is not None else None
    if out is not None and (problem := unwritable_reason(os.path.dirname(out))):
        raise ConfigError(f"--out {args.out}: {problem}")
    sys.stdout.write(table)
    if out is not None:
        with open(out + ".tmp", "w") as f:
            f.write(table)
        os.replace(out + ".tmp", out)


def main(argv=None) -> int:
    args = parse_cli(Cli, argv)
    try:
        if isinstance(args, Rerun):
            rerun(args)
        else:
            report(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
