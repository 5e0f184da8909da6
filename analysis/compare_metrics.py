"""Where two runs' training curves part: one metrics.csv (or curves.csv) column of both runs, side by side at chosen
iterations, and the first iteration at which they differ by more than a relative tolerance.

  python analysis/compare_metrics.py RUN_A RUN_B --column mean_return --iterations 0 1 2 4 9 19 39 59

RUN_A, RUN_B: run folders holding metrics.csv (runs/<run> or a committed record) or curves.csv (a record of
`analysis/grid_tables.py collect`, whose values are rounded to 6 significant digits). For two runs of one config on
different machines or thread counts, iteration 0 agrees to rounding and the first large difference says when the
rounding has grown into another trajectory.
"""

import csv
import os
import sys
from dataclasses import dataclass
from typing import Tuple

import tyro


@dataclass
class Args:
    run_a: tyro.conf.Positional[str]
    """first run folder (holds metrics.csv)"""
    run_b: tyro.conf.Positional[str]
    """second run folder"""
    column: str = "mean_return"
    """the metrics.csv column to compare"""
    iterations: Tuple[int, ...] = (0, 1, 2, 4, 9, 19, 39, 59)
    """iterations to print side by side"""
    rtol: float = 1e-3
    """relative difference that counts as 'parted'"""


def read_column(run: str, column: str) -> dict:
    """One column by iteration, from metrics.csv or else from curves.csv (an `analysis/grid_tables.py collect`
    record, rounded)."""
    path = os.path.join(run, "metrics.csv")
    if not os.path.isfile(path):
        path = os.path.join(run, "curves.csv")
    if not os.path.isfile(path):
        raise ValueError(f"{run}: no metrics.csv or curves.csv")
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if rows and column not in rows[0]:
        raise ValueError(f"--column {column!r}: not a column of {path}; choose one of: {', '.join(rows[0])}")
    return {int(r["iteration"]): float(r[column]) for r in rows}


def first_parting(a: dict, b: dict, rtol: float):
    """The first common iteration at which |a - b| > rtol x max(|a|, |b|), or None."""
    for it in sorted(set(a) & set(b)):
        if abs(a[it] - b[it]) > rtol * max(abs(a[it]), abs(b[it]), 1e-300):
            return it
    return None


def main(argv=None) -> int:
    args = tyro.cli(Args, args=argv)
    if not args.rtol >= 0:
        print(f"error: --rtol must be a number >= 0, got {args.rtol}", file=sys.stderr)
        return 2
    try:
        a, b = read_column(args.run_a, args.column), read_column(args.run_b, args.column)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.column} of A = {args.run_a} and B = {args.run_b}\n")
    print("| iteration | A | B | relative difference |")
    print("|---|---|---|---|")
    for it in args.iterations:
        if it in a and it in b:
            rel = abs(a[it] - b[it]) / max(abs(a[it]), abs(b[it]), 1e-300)
            print(f"| {it} | {a[it]:.10g} | {b[it]:.10g} | {rel:.1e} |")
    parted = first_parting(a, b, args.rtol)
    where = "never" if parted is None else f"at iteration {parted}"
    print(f"\nfirst relative difference > {args.rtol:g}: {where} (common iterations: {len(set(a) & set(b))})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
