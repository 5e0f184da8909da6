"""How often a last-bit change flips a seed's verdict: the records of one grid, paired by run name (same config and
seed) with the records of the same runs made again with a change that touches only the last bits of the arithmetic
(another torch thread count, another kind of CPU), read at the headline statistic (the paper-cadence best).

  python sweep.py beta --betas 0 --threads-per-run 2 --runs-dir runs/flip --results-dir runs/flip/records
  python analysis/flip_rate.py --records results/release/beta --reruns runs/flip/records/beta --out runs/flip/table.md

Per task: how many seeds change their reproduction-rule outcome, and how far their headline dwell moves
(the largest and the median absolute change); the numerics signature of each side, as the records carry it.
"""

import json
import os
import sys
from dataclasses import dataclass
from typing import Dict, List, Optional

import numpy as np

from stabilize_utils.cli import ConfigError, parse_cli, real_path, unwritable_reason
from stabilize_utils.statistics import meets_rule


@dataclass
class Args:
    records: str
    """a grid's records (<results-dir>/<experiment>/: one folder per run with summary.json)"""
    reruns: str
    """the same runs made again with a last-bit change, as records of the same form"""
    out: Optional[str] = None
    """also write the table to this markdown file (None: print only)"""


def read_summaries(folder: str) -> Dict[str, dict]:
    """run name -> summary.json of every finished record in a grid's records folder."""
    if not os.path.isdir(folder):
        raise ConfigError(f"{folder}: not a folder of records")
    out = {}
    for name in sorted(os.listdir(folder)):
        path = os.path.join(folder, name, "summary.json")
        if os.path.isfile(path):
            with open(path) as f:
                out[name] = json.load(f)
    return out


def headline(summary: dict) -> Optional[dict]:
    return summary.get("paper_cadence_best")


def signature(summaries: List[dict]) -> str:
    found = sorted({(s.get("provenance") or {}).get("numerics") or "not recorded" for s in summaries})
    return "; ".join(found)


def flip_table(records: Dict[str, dict], reruns: Dict[str, dict]) -> str:
    """Per task, over the runs both sides have: outcome flips, the largest and median |change| of headline dwell."""
    pairs = [(records[n], reruns[n]) for n in sorted(set(records) & set(reruns)) if headline(records[n])]
    if not pairs:
        raise ConfigError("no run in both folders with a paper-cadence best (records made before it are not read)")
    rows = ["| task | seeds paired | rule outcome flipped | max \\|Δ dwell\\| (s) | median \\|Δ dwell\\| (s) |"]
    rows.append("|---|---|---|---|---|")
    for task in sorted({a["task"] for a, _ in pairs}):
        mine = [(a, b) for a, b in pairs if a["task"] == task]
        flipped = [a["seed"] for a, b in mine if meets_rule(headline(a)) != meets_rule(headline(b))]
        moves = [abs(headline(a)["dwell"] - headline(b)["dwell"]) for a, b in mine]
        seeds = f" (seed{'s' * (len(flipped) > 1)} {' '.join(map(str, flipped))})" if flipped else ""
        rows.append(
            f"| {task} | {len(mine)} | {len(flipped)} of {len(mine)}{seeds} | {max(moves):.2f} | "
            f"{float(np.median(moves)):.2f} |"
        )
    rows.append("")
    rows.append(f"Records: {signature([a for a, _ in pairs])}. Reruns: {signature([b for _, b in pairs])}.")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    args = parse_cli(Args, argv, description=__doc__.split("\n\n")[0])
    try:
        table = flip_table(read_summaries(real_path(args.records)), read_summaries(real_path(args.reruns)))
        if args.out is not None and (problem := unwritable_reason(os.path.dirname(real_path(args.out)))):
            raise ConfigError(f"--out {args.out}: {problem}")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(table)
    if args.out is not None:
        with open(real_path(args.out), "w") as f:
            f.write(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
