"""Before/after table of two benchmarks/throughput.py outputs (JSON lines, one per task): speed ratios of a change.

  python benchmarks/compare.py results/speed/before.jsonl results/speed/after.jsonl > results/speed/before_after.md

Machines here change speed by up to 3x from one minute to the next, so beside the raw ratio after/before of training
SPS the table gives the ratio of training SPS *normalized by the same run's raw per-step physics SPS*
((train / raw_step) after over before), which cancels a change of machine speed between the two measurements. The
last two columns (NaN for records older than them): ppo_update's seconds per iteration and the train / env ratio
that leaves even with a rollout that costs nothing but the env's steps (benchmarks/throughput.py).
"""

import json
import sys


def load(path):
    with open(path) as f:
        return {row["task"]: row for row in map(json.loads, filter(str.strip, f))}


def main(before_path: str, after_path: str) -> None:
    before, after = load(before_path), load(after_path)
    print(
        "| task | threads | training SPS before | after | after / before | normalized by raw_step: after / before "
        "| train / env before | after | env / raw_step before | after | train physics / raw_step before | after "
        "| spread of train SPS before, after | ppo_update s / iteration after | train / env ceiling after |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for task in [t for t in after if t in before]:
        b, a = before[task], after[task]
        normalized = (a["train_sps"] / a["raw_step_sps"]) / (b["train_sps"] / b["raw_step_sps"])
        print(
            f"| {task} | {a['threads']} | {b['train_sps']:,.0f} | {a['train_sps']:,.0f} | "
            f"{a['train_sps'] / b['train_sps']:.2f} | {normalized:.2f} | {b['train_over_env']:.2f} | "
            f"{a['train_over_env']:.2f} | {b['env_over_raw_step']:.2f} | {a['env_over_raw_step']:.2f} | "
            f"{b['train_physics_over_raw_step']:.2f} | {a['train_physics_over_raw_step']:.2f} | "
            f"{b['train_spread']:.2f}, {a['train_spread']:.2f} | {a.get('update_s', float('nan')):.2f} | "
            f"{a.get('train_over_env_bound', float('nan')):.2f} |"
        )


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: python benchmarks/compare.py BEFORE.jsonl AFTER.jsonl", file=sys.stderr)
        sys.exit(2)
    main(*sys.argv[1:])
