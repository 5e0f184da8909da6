"""Late-training trend of every recorded run: is mean r0 (and evaluation dwell) still rising at the end?

  python analysis/late_trend.py                      # writes results/late_trend.md and results/late_trend.csv

For each run folder under the given experiment folders (default: results/beta, results/no-velocity, results/cap,
results/completeness; a run recorded in several is listed once) it reads the committed per-iteration curve
(`curves.csv`, or `metrics.csv` + `eval.jsonl` for records made by `analysis/grid_tables.py collect`) and fits a
least-squares line over the last `--last` iterations (default 100; all of a shorter run) to

- mean r0: the training rollout's mean zeroth-order reward per step (`mean_r0`, one value per iteration);
- eval dwell: the deterministic evaluation's dwell (`eval_dwell`, one value per evaluation in the window).

The slope is given per 100 iterations with a 95 % interval. Consecutive iterations are correlated (lag-1
autocorrelation of the r0 residuals up to 0.8 in the planar beta = 0 runs), so the plain least-squares standard error
is too small. It is widened for AR(1) residuals: rho = the residuals' lag-1 autocorrelation plus its small-sample
bias (1 + 3 rho) / n, clipped to [0, 0.99]; SE x sqrt((1 + rho) / (1 - rho)); Student's t with n_eff - 2 degrees of
freedom, n_eff = n (1 - rho) / (1 + rho). The evaluation fits have 6-11 points, too few to estimate their own
autocorrelation, so they take rho from the r0 residuals at the evaluation spacing (10 or 20 iterations), i.e. they
assume the evaluations are correlated as the training curve is. `python analysis/late_trend.py --check-coverage 2000`
simulates AR(1) noise around a flat line (100 points) and writes how often the interval holds 0 to
results/late_trend_coverage.txt. Verdict: "rising" if the interval lies above 0, "falling" if below, "flat" if it
contains 0 (no trend that this window can show). Reads only committed records; no checkpoints.
"""

import csv
import json
import math
import os
import re
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np
import tyro

NAME = re.compile(
    r"^(?P<task>.+?)__beta(?P<beta>[^_]+)__cap(?P<cap>[^_]+)__(?P<obs>.+?)__(?P<preset>[^_]+)"
    r"__s(?P<seed>\d+)__[0-9a-f]+$"
)


@dataclass
class Args:
    experiments: List[str] = field(
        default_factory=lambda: ["results/beta", "results/no-velocity", "results/cap", "results/completeness"]
    )
    """experiment folders holding run records (one sub-folder per run)"""
    last: int = 100
    """fit over the last this many iterations of each run"""
    check_coverage: int = 0
    """if > 0: only simulate this many AR(1) series per case and print the interval's coverage of a zero slope"""
    out: Optional[str] = "results/late_trend"
    """write <out>.md and <out>.csv, or <out>_coverage.txt with --check-coverage (None: print only)"""


def t_cdf(t: float, df: int) -> float:
    """Student's t CDF for integer df (Abramowitz & Stegun 26.7.3-4)."""
    th = math.atan(t / math.sqrt(df))
    if df == 1:
        a = 2 * th / math.pi
    else:
        c2, s = math.cos(th) ** 2, 0.0
        if df % 2:
            term = math.cos(th)
            s = term
            for k in range(3, df - 1, 2):
                term *= c2 * (k - 1) / k
                s += term
            a = 2 / math.pi * (th + math.sin(th) * s)
        else:
            term, s = 1.0, 1.0
            for k in range(2, df - 1, 2):
                term *= c2 * (k - 1) / k
                s += term
            a = math.sin(th) * s
    return 0.5 + 0.5 * a


def t_quantile(p: float, df: int) -> float:
    lo, hi = 0.0, 1000.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if t_cdf(mid, df) < p else (lo, mid)
    return 0.5 * (lo + hi)


def residuals(x: np.ndarray, y: np.ndarray):
    xc = x - x.mean()
    sxx = float(xc @ xc)
    slope = float(xc @ (y - y.mean())) / sxx
    return slope, y - y.mean() - slope * xc, sxx


def autocorr(e: np.ndarray, lag: int) -> float:
    """Lag autocorrelation of residuals plus the small-sample bias (1 + 3 rho) / n, clipped to [0, 0.99]."""
    ss = float(e @ e)
    if ss <= 0.0 or lag >= len(e):
        return 0.0
    rho = float(e[lag:] @ e[:-lag]) / ss
    return min(max(rho + (1 + 3 * rho) / len(e), 0.0), 0.99)


def fit(x: np.ndarray, y: np.ndarray, rho: Optional[float] = None):
    """Least-squares slope, its standard error widened for AR(1) residuals (rho: their lag-1 autocorrelation,
    estimated from the residuals when None) and the t degrees of freedom n_eff - 2."""
    n = len(x)
    slope, e, sxx = residuals(x, y)
    if rho is None:
        rho = autocorr(e, 1)
    se = math.sqrt(float(e @ e) / (n - 2) / sxx) * math.sqrt((1 + rho) / (1 - rho))
    return slope, se, max(int(n * (1 - rho) / (1 + rho)) - 2, 1)


def read_curve(run_dir: str):
    """(iterations, mean_r0, eval iterations, eval dwell) from curves.csv or metrics.csv + eval.jsonl."""
    path = os.path.join(run_dir, "curves.csv")
    if os.path.exists(path):
        with open(path) as f:
            rows = list(csv.DictReader(f))
        it = np.array([int(r["iteration"]) for r in rows])
        r0 = np.array([float(r["mean_r0"]) for r in rows])
        ev = [(int(r["iteration"]), float(r["eval_dwell"])) for r in rows if r.get("eval_dwell")]
    else:
        with open(os.path.join(run_dir, "metrics.csv")) as f:
            rows = list(csv.DictReader(f))
        it = np.array([int(r["iteration"]) for r in rows])
        r0 = np.array([float(r["mean_r0"]) for r in rows])
        ev = {}
        with open(os.path.join(run_dir, "eval.jsonl")) as f:
            for line in f:
                d = json.loads(line)
                ev[int(d["iteration"])] = float(d["dwell"])
        ev = sorted(ev.items())
    ev_it = np.array([i for i, _ in ev], dtype=float)
    ev_d = np.array([d for _, d in ev], dtype=float)
    return it, r0, ev_it, ev_d


def trend(x, y, rho=None, conf=0.95):
    if len(x) < 4:
        return None
    slope, se, df = fit(x.astype(float), y, rho)
    q = t_quantile(0.5 + conf / 2, df)
    lo, hi = (slope - q * se) * 100, (slope + q * se) * 100
    verdict = "rising" if lo > 0 else "falling" if hi < 0 else "flat"
    return dict(slope=slope * 100, se=se * 100, lo=lo, hi=hi, verdict=verdict, n=len(x))


def coverage(series: int, seed: int = 0):
    """Fraction of simulated AR(1) series around a flat line whose 95 % interval holds 0, one line per case."""
    rng, lines = np.random.default_rng(seed), []
    for n in (100,):
        x = np.arange(n, dtype=float)
        for phi in (0.0, 0.5, 0.8):
            hits = 0
            for _ in range(series):
                z = rng.normal(size=n)
                e = np.empty(n)
                e[0] = z[0] / math.sqrt(1 - phi**2)
                for t in range(1, n):
                    e[t] = phi * e[t - 1] + z[t]
                hits += trend(x, e)["verdict"] == "flat"
            lines.append(f"n {n:3d}  AR(1) phi {phi:.1f}: interval holds 0 in {hits / series:.3f} of {series} series")
            print(lines[-1])
    return lines


def command_line(args: Args) -> str:
    """The command that writes these tables (the defaults left out)."""
    parts = ["python analysis/late_trend.py"]
    if args.experiments != Args().experiments:
        parts.append("--experiments " + " ".join(args.experiments))
    if args.last != Args().last:
        parts.append(f"--last {args.last}")
    if args.out != Args().out:
        parts.append(f"--out {args.out}")
    return " ".join(parts)


def main(args: Args):
    if args.check_coverage > 0:
        lines = coverage(args.check_coverage)
        if args.out:
            with open(args.out + "_coverage.txt", "w") as f:
                f.write(
                    f"python analysis/late_trend.py --check-coverage {args.check_coverage}\n" + "\n".join(lines) + "\n"
                )
        return
    runs = {}
    for exp in args.experiments:
        for name in sorted(os.listdir(exp)):
            d = os.path.join(exp, name)
            m = NAME.match(name)
            if m and os.path.isdir(d) and name not in runs:
                runs[name] = (d, m)
    rows = []
    for name, (d, m) in runs.items():
        it, r0, ev_it, ev_d = read_curve(d)
        last_it = int(it.max())
        w0 = max(last_it - args.last + 1, int(it.min()))  # a run shorter than the window: all of it
        sel = it >= w0
        r = trend(it[sel], r0[sel])
        esel = ev_it >= w0
        # too few evaluations to estimate their own autocorrelation: take the r0 residuals' at the evaluation spacing
        spacing = int(np.median(np.diff(ev_it[esel]))) if esel.sum() > 1 else 1
        rho_ev = autocorr(residuals(it[sel].astype(float), r0[sel])[1], spacing)
        e = trend(ev_it[esel], ev_d[esel], rho_ev)
        rows.append(
            dict(
                run=name,
                task=m["task"],
                beta=float(m["beta"]),
                cap=m["cap"],
                obs=m["obs"],
                seed=int(m["seed"]),
                iterations=last_it + 1,
                window=f"{w0}-{last_it}",
                r0_start=float(r0[sel][:10].mean()),
                r0_end=float(r0[sel][-10:].mean()),
                r0=r,
                dwell=e,
            )
        )
    rows.sort(key=lambda r: (r["task"], r["obs"], r["cap"], r["beta"], r["seed"]))

    def num(v, sign=True):  # 3 decimals, or 2 significant digits for values that would round to 0
        fmt = ("+" if sign else "") + (".3f" if v == 0 or abs(v) >= 5e-4 else ".1e")
        return format(v, fmt)

    def cell(t):
        return (
            ("-", "-", "-")
            if t is None
            else (f"{num(t['slope'])} ± {num(t['se'], False)}", f"[{num(t['lo'])}, {num(t['hi'])}]", t["verdict"])
        )

    head = (
        "| task | obs | cap | β | seed | window | r0, mean of first / last 10 | r0 slope per 100 it ± SE | "
        "95 % interval | r0 trend | eval dwell slope per 100 it (s) ± SE | 95 % interval | dwell trend | "
        "evals |\n" + "|---" * 14 + "|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['obs']} | {r['cap']} | {r['beta']:g} | {r['seed']} | {r['window']} | "
            f"{r['r0_start']:.3f} / {r['r0_end']:.3f} | "
            + " | ".join(cell(r["r0"]))
            + " | "
            + " | ".join(cell(r["dwell"]))
            + f" | {r['dwell']['n'] if r['dwell'] else 0} |"
        )
    table = "\n".join(lines)
    print(table)
    if args.out:
        with open(args.out + ".md", "w") as f:
            f.write(
                f"Late-training trend, last {args.last} iterations of each run (`{command_line(args)}`; "
                'least-squares line, SE widened for AR(1) residuals, 95 % t interval; "flat" = the interval '
                "contains 0). r0 = training rollout mean r0 per step; eval dwell = the deterministic "
                "evaluation's dwell, one point per evaluation in the window (their count: evals; rho from the r0 "
                "residuals at the evaluation spacing; coverage check: `results/late_trend_coverage.txt`). "
                "A verdict on a slope of order 1e-4 or less (written in e-notation) is about a curve that "
                "is constant to 3 decimals, e.g. a "
                "policy that stays still.\n\n" + table + "\n"
            )
        with open(args.out + ".csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(
                [
                    "run",
                    "task",
                    "obs",
                    "cap",
                    "beta",
                    "seed",
                    "iterations",
                    "window",
                    "r0_first10",
                    "r0_last10",
                    "r0_slope_per100",
                    "r0_se",
                    "r0_lo95",
                    "r0_hi95",
                    "r0_trend",
                    "dwell_slope_per100",
                    "dwell_se",
                    "dwell_lo95",
                    "dwell_hi95",
                    "dwell_trend",
                    "evals",
                ]
            )
            for r in rows:
                t, e = r["r0"], r["dwell"] or {}
                w.writerow(
                    [
                        r["run"],
                        r["task"],
                        r["obs"],
                        r["cap"],
                        f"{r['beta']:g}",
                        r["seed"],
                        r["iterations"],
                        r["window"],
                        f"{r['r0_start']:.4f}",
                        f"{r['r0_end']:.4f}",
                        f"{t['slope']:.4f}",
                        f"{t['se']:.4f}",
                        f"{t['lo']:.4f}",
                        f"{t['hi']:.4f}",
                        t["verdict"],
                        *(f"{e[k]:.4f}" if k in e else "" for k in ("slope", "se", "lo", "hi")),
                        e.get("verdict", ""),
                        e.get("n", 0),
                    ]
                )


if __name__ == "__main__":
    main(tyro.cli(Args))
