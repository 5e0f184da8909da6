"""IPOPT solve time of to_ipopt.py's swing-up NLP, compiled (CasADi jit, gcc) vs interpreted, from the same guess
(a benchmark that prints figures, not a test; run it on an idle core).

  python benchmarks/ipopt_solve_time.py                                  # both plants, beta 0 / 1 / 10, start 0
  python benchmarks/ipopt_solve_time.py --tasks acrobot --betas 0 --starts 0 1 2 --out /tmp/ipopt_time.jsonl
  python benchmarks/ipopt_solve_time.py --report results/speed/ipopt_solve_time.jsonl   # per-beta table (markdown)

Every (plant, beta, start) is solved from the `hold` guess (the start state held, zero torque) with --jit and with
--no-jit, one after the other, so that both see the same machine load; one JSON line per pair: iterations, IPOPT
status, wall seconds of the solve call (IPOPT with its function evaluations; the NLP's construction and the jit's
compile are timed separately, as build_s) and the objectives, which must agree to IPOPT's tolerance.
"""

import json
import sys
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import to_ipopt as to
from stabilize_utils.cli import parse_cli


@dataclass
class Args:
    tasks: Tuple[str, ...] = ("acrobot", "pendubot")
    """plants: acrobot, pendubot"""
    betas: Tuple[float, ...] = (0.0, 1.0, 10.0)
    """velocity weights"""
    starts: Tuple[int, ...] = (0,)
    """indices into to_ipopt's bank of hanging-down starts (default bank: 8 states, seed 0)"""
    horizon: int = 600
    """control steps (the protocol's 600)"""
    max_iter: int = 1000
    """IPOPT iteration limit (the protocol's 1000)"""
    ipopt_option: Tuple[str, ...] = ()
    """extra IPOPT options NAME=VALUE for a trial (e.g. mu_strategy=adaptive; a number stays a number), recorded in
    each line; the protocol's own solves use none"""
    jit_only: bool = False
    """solve only with --jit (no interpreted solve beside it: its no_jit_* fields are null)"""
    out: Optional[str] = None
    """also append the JSON lines to this file"""
    report: Optional[str] = None
    """solve nothing: print the per-(plant, beta) table of this file's JSON lines (mean solve seconds, jit and not,
    over the solves IPOPT reports as converged, and over all)"""


def report(path: str) -> str:
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    out = [
        "| plant | β | starts | converged (jit) | mean iterations | jit: mean s, converged | jit: mean s, all | "
        "no jit: mean s, all | no jit / jit |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    options = lambda r: json.dumps(r.get("ipopt_options", {}), sort_keys=True)  # noqa: E731
    for task, beta, extra in sorted({(r["task"], r["beta"], options(r)) for r in rows}):
        group = [r for r in rows if r["task"] == task and r["beta"] == beta and options(r) == extra]
        ok = [r for r in group if r["jit_status"] == "Solve_Succeeded"]

        def mean(xs):  # over the lines that have the figure (a --jit-only line has no interpreted solve)
            xs = [x for x in xs if x is not None]
            return f"{sum(xs) / len(xs):.1f}" if xs else "–"

        out.append(
            f"| {task}{'' if extra == '{}' else ' ' + extra} | {beta:g} | "
            f"{' '.join(str(r['start']) for r in group)} | {len(ok)} of {len(group)} | "
            f"{mean([r['jit_iterations'] for r in group])} | {mean([r['jit_wall_s'] for r in ok])} | "
            f"{mean([r['jit_wall_s'] for r in group])} | {mean([r['no_jit_wall_s'] for r in group])} | "
            f"{mean([r.get('speedup') for r in group])} |"
        )
    return "\n".join(out)


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    if args.report is not None:
        print(report(args.report))
        return 0
    unknown = [t for t in args.tasks if t not in to.TASK_XML]
    if unknown or not args.starts or min(args.starts) < 0:
        print(
            f"error: --tasks {' '.join(unknown)} / --starts: tasks from {', '.join(to.TASK_XML)}, starts >= 0",
            file=sys.stderr,
        )
        return 2
    options = {}
    for item in args.ipopt_option:
        name, sep, value = item.partition("=")
        if not sep or not name:
            print(f"error: --ipopt-option {item!r}: NAME=VALUE, e.g. mu_strategy=adaptive", file=sys.stderr)
            return 2
        try:
            options[name] = int(value)
        except ValueError:
            try:
                options[name] = float(value)
            except ValueError:
                options[name] = value
    # to_ipopt's default bank (its size fixes every start: the speeds are drawn after all the angles)
    for task in args.tasks:
        bank = to.hanging_bank(task, max(to.Args.bank_size, max(args.starts) + 1), 0)
        plant = to.load_plant(task)
        nlps = {}
        for jit in (True,) if args.jit_only else (True, False):
            started = time.perf_counter()
            nlps[jit] = to.SwingUpNLP(plant, args.horizon, 20.0, args.max_iter, 1e-8, jit=jit, ipopt_options=options)
            nlps[jit].build_s = time.perf_counter() - started
        for beta in args.betas:
            for start in args.starts:
                s0 = bank[start]
                solved = {jit: nlp.solve(s0, beta, nlp.initial_guess(s0)) for jit, nlp in nlps.items()}
                row = dict(task=task, beta=beta, start=start, horizon=args.horizon)
                if options:
                    row["ipopt_options"] = options
                for jit, name in ((True, "jit"), (False, "no_jit")):
                    if jit not in solved:
                        row.update({f"{name}_{k}": None for k in ("iterations", "status", "wall_s", "objective")})
                        continue
                    r = solved[jit]
                    row.update(
                        {
                            f"{name}_iterations": r["iterations"],
                            f"{name}_status": r["status"],
                            f"{name}_wall_s": round(r["wall_s"], 3),
                            f"{name}_objective": r["objective"],
                            f"{name}_build_s": round(nlps[jit].build_s, 2),
                        }
                    )
                if not args.jit_only:
                    row["speedup"] = round(row["no_jit_wall_s"] / max(row["jit_wall_s"], 1e-9), 2)
                line = json.dumps(row)
                print(line, flush=True)
                if args.out:
                    with open(args.out, "a") as f:
                        f.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
