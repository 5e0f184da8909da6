"""Reported statistics of a run (docs/ppo_stabilize.md, Reported statistics), each from the run's evaluations (eq. 7
records: success_rate, dwell, occupancy) in iteration order, and the reproduction rule they are judged by."""

from typing import List, Optional

import numpy as np

# The reproduction rule: a seed reproduces "PPO stabilizes the task" when its headline statistic has success rate
# >= RULE_SUCCESS and dwell >= RULE_DWELL s; the cpu-long stopping rule applies the same thresholds to the median of
# the last STOP_WINDOW evaluations: the last-10 median, so that a run ends only once it holds the set by the statistic
# its "held" verdict reads (a shorter window ends a run as soon as 3 of 5 evaluations are over, not yet held)
RULE_SUCCESS, RULE_DWELL = 0.9, 5.0
PAPER_CHECKPOINTS = 16  # the paper's checkpoints: every 150 of 2299 iterations, the last included
LAST_EVALUATIONS = 10  # the "last-10 median"
STOP_WINDOW = LAST_EVALUATIONS  # the stopping rule reads the median of this many last evaluations


def is_better_evaluation(new: dict, best: Optional[dict]) -> bool:
    """Does evaluation `new` replace `best` as the run's best (summary "best", best.pt)? Highest dwell wins; equal
    dwells go to the higher success rate; a full tie keeps the earlier evaluation (strict >)."""
    return best is None or (new["dwell"], new["success_rate"]) > (best["dwell"], best["success_rate"])


def best_of(evaluations: List[dict]) -> Optional[dict]:
    """The evaluation is_better_evaluation ranks first (None for none)."""
    best = None
    for e in evaluations:
        best = e if is_better_evaluation(e, best) else best
    return best


def paper_cadence(evaluations: List[dict], k: int = PAPER_CHECKPOINTS) -> List[dict]:
    """The k evaluations evenly spaced over the run, the first and the last included (all of them when fewer): the
    positions round(linspace(0, n - 1, k)) of the list."""
    n = len(evaluations)
    positions = sorted({int(i) for i in np.round(np.linspace(0, n - 1, min(k, n)))}) if n else []
    return [evaluations[i] for i in positions]


def median_of_last(evaluations: List[dict], k: int) -> Optional[dict]:
    """Per metric, the median over the last k evaluations (None for none)."""
    last = evaluations[-k:]
    if not last:
        return None
    return {key: float(np.median([e[key] for e in last])) for key in ("success_rate", "dwell", "occupancy")}


def meets_rule(e: Optional[dict]) -> bool:
    """The reproduction rule on one evaluation or statistic: success rate >= RULE_SUCCESS and dwell >= RULE_DWELL."""
    return e is not None and e["success_rate"] >= RULE_SUCCESS and e["dwell"] >= RULE_DWELL


def run_statistics(evaluations: List[dict]) -> dict:
    """The reported statistics of a run: paper-cadence best (the headline), final, median of the last 10 and the
    best over every evaluation (a secondary figure: a maximum over more noisy evaluations is biased upward)."""
    return dict(
        paper_cadence_best=best_of(paper_cadence(evaluations)),
        final=evaluations[-1] if evaluations else None,
        last10_median=median_of_last(evaluations, LAST_EVALUATIONS),
        best_all=best_of(evaluations),
    )
