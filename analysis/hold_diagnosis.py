"""Why a planar swing-up policy reaches Table 4's set but does not stay: where each visit to it ends.

  python analysis/hold_diagnosis.py               # every beta = 0, full-observation planar run in results/long/
  python analysis/hold_diagnosis.py --runs results/long/<run> ... --out <folder>

Replays a run's checkpoints (best.pt and the latest model_<it>.pt) on its selection bank with the deterministic
policy, as ppo_stabilize.evaluate does, records every step's state, and splits Table 4's set C into its conditions:
every absolute angle within 0.15 rad of upright ("upright", the configuration part) and every joint speed under
0.5 (rad/s, m/s for the cart). Per checkpoint it reports
- eq. 7's success rate, dwell and occupancy (and whether they equal the eval.jsonl line of that iteration),
- the share of steps upright, the dwell of "upright" alone (eq. 7 with the speed conditions dropped), and the share
  of upright steps inside C: how often the links are up but too fast,
- when C is first entered (the time after the start of the first step inside, mean over the trajectories that
  enter), when the longest visit (the dwell's) starts, and the share of trajectories inside C at the episode's last
  step (held to the end: the dwell is then bounded by the time it took to settle),
- visits to C per trajectory and their mean length, and what ends a visit: the conditions that fail at the first
  step outside (angle, or the speed of which joint),
- the median joint speeds over the upright steps outside C, and the full turns of link 1 per episode (a policy
  that swings over the top and around again turns; one that brakes into the set does not).
Writes <out>/table.md and <out>/hold_diagnosis.json and prints the table. A diverged trajectory counts as outside
from its divergence on, as in evaluate.
"""

import glob
import json
import math
import os
import sys
from dataclasses import dataclass, field
from typing import List, Tuple

import numpy as np
import torch

import ppo_stabilize as ps
from stabilize_utils.arrays import PhysState
from stabilize_utils.cli import ConfigError, parse_cli
from stabilize_utils.run_folder import atomic_write_json, latest_checkpoint, recorded_evaluation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository (this file is in analysis/)

PLANAR_TASKS = ("acrobot", "pendubot", "cartpole", "double_cartpole")


@dataclass
class Args:
    runs: List[str] = field(default_factory=list)
    """run folders (empty: every beta = 0, full-observation planar-task run in results/long/)"""
    out: str = os.path.join(ROOT, "results", "long", "hold_diagnosis")
    """output folder"""
    threads: int = 1
    """MuJoCo and torch threads (the metrics do not depend on them)"""


def condition_names(task: ps.Task) -> List[str]:
    """Table 4's conditions of a planar task, in the order of condition_table's columns."""
    links = len(task.hinge_dofs)
    angles = ["theta1", "theta2a"][:links]
    speeds = (["v_cart"] if task.cart_dof is not None else []) + ["dtheta1", "dtheta2"][:links]
    return angles + speeds


def condition_table(task: ps.Task, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Which of Table 4's conditions hold (ppo_stabilize.planar_conditions), (..., conditions) booleans from qpos
    (..., nq) and qvel (..., nv), in condition_names' order."""
    flat = PhysState(qpos.reshape(-1, qpos.shape[-1]), qvel.reshape(-1, qvel.shape[-1]), None, None)
    angles = ps.planar_absolute_angles(flat.qpos, task.hinge_dofs[0], len(task.hinge_dofs))
    angles_ok, speeds_ok = ps.planar_conditions(angles, flat.qvel)
    return np.concatenate([angles_ok, speeds_ok], axis=-1).reshape(*qpos.shape[:-1], -1)


def visits(inside: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contiguous runs of True in each column of inside (T, N): (trajectory, first step, length) per visit, in time
    order per trajectory. A visit that lasts to the last step is cut there."""
    padded = np.zeros((inside.shape[0] + 2, inside.shape[1]), dtype=np.int8)
    padded[1:-1] = inside
    change = np.diff(padded, axis=0)  # +1 where a visit starts, -1 one step after it ends
    start_t, start_n = np.nonzero(change.T == 1)[::-1]  # column-major: per trajectory, in time order
    end_t, _ = np.nonzero(change.T == -1)[::-1]
    return start_n, start_t, end_t - start_t


def full_turns(theta: np.ndarray) -> np.ndarray:
    """Whole turns per trajectory of an angle trajectory theta (T, N) sampled finely enough to unwrap: the net
    unwrapped travel |end - start| // 2 pi (swings back and forth add nothing)."""
    unwrapped = np.unwrap(theta, axis=0)
    return np.floor(np.abs(unwrapped[-1] - unwrapped[0]) / (2.0 * math.pi)).astype(int)


def state_of_observation(task: ps.Task, obs: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of full planar observations [cart x]? + [cos hinge, sin hinge] + [qvel] (hinge angles wrapped)."""
    cart, links = int(task.cart_dof is not None), len(task.hinge_dofs)
    cos, sin = obs[:, cart : cart + links], obs[:, cart + links : cart + 2 * links]
    qpos = np.concatenate([obs[:, :cart], np.arctan2(sin, cos)], axis=1)
    return qpos, obs[:, cart + 2 * links :]


def replay(cfg: dict, ckpt: dict, threads: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(qpos (T, N, nq), qvel (T, N, nv), C (T, N) as the env reported it, counted (T, N)) after each control step
    of ppo_stabilize.evaluate's own episode (deterministic policy, every bank state), read off its env.step; counted
    is False from a trajectory's divergence on. The last step's state is read back from its observation (float32),
    which the full observation allows."""
    task = ps.task_of(cfg)
    agent = ps.agent_from_checkpoint(ckpt, cfg)
    torch.set_num_threads(threads)
    env = ps.env_for(cfg, cfg["eval_bank_size"], threads, sim="mujoco")
    qpos, qvel, success, counted = [], [], [], []
    diverged = np.zeros(env.num_envs, dtype=bool)
    env_step = env.step

    def recording_step(actions):
        nonlocal diverged
        out = env_step(actions)
        info, s = out[4], env.physics_state()
        q, v = s.qpos.copy(), s.qvel.copy()
        if "final_obs" in info:  # the env restarted these at their episode's end: take the state it ended in
            ended = info["_final_obs"]
            q[ended], v[ended] = state_of_observation(task, info["final_obs"][ended])
        qpos.append(q)
        qvel.append(v)
        counted.append(~diverged & ~info["diverged"])
        diverged = diverged | info["diverged"]
        success.append(info["success"].copy())
        return out

    env.step = recording_step
    try:
        ps.evaluate(agent, env, ps.start_bank(task, cfg["eval_bank_size"]), torch.device("cpu"), cfg["action_clip"])
    finally:
        env.close()
    return np.stack(qpos), np.stack(qvel), np.stack(success), np.stack(counted)


def diagnose(task: ps.Task, qpos, qvel, success, counted, dt: float) -> dict:
    """The hold diagnosis of one replay (see the module docstring)."""
    names = condition_names(task)
    holds = condition_table(task, qpos, qvel)  # (T, N, conditions)
    links = len(task.hinge_dofs)
    inside = success.astype(bool) & counted  # eq. 7's C, as evaluate counts it
    # the conditions must give the env's C; the last step's state is float32 (read back from its observation)
    if not np.array_equal((holds.all(axis=-1) & counted)[:-1], inside[:-1]):
        raise AssertionError("the conditions' conjunction differs from the env's C")
    upright = holds[..., :links].all(axis=-1) & counted
    entered = inside.any(axis=0)
    trajectory, start, length = visits(inside)
    longest_start = np.full(inside.shape[1], -1)
    for n in np.unique(trajectory):  # where each trajectory's longest visit starts (the first, among equals)
        mine = trajectory == n
        longest_start[n] = start[mine][np.argmax(length[mine])]
    end = start + length  # the first step outside; a visit cut at the episode's end has none
    ended = end < inside.shape[0]
    failing = ~holds[end[ended], trajectory[ended]]  # (ended visits, conditions)
    too_fast = upright & ~inside
    speeds = np.abs(qvel[too_fast])  # (steps, nv)
    speed_names = names[links:]
    result = ps.success_metrics(inside, dt)
    result.update(
        upright_share=float(upright.mean()),
        upright_dwell=ps.success_metrics(upright, dt)["dwell"],
        inside_share_of_upright=float(inside.sum() / max(upright.sum(), 1)),
        first_entry_s=float((np.argmax(inside[:, entered], axis=0) + 1).mean() * dt) if entered.any() else None,
        longest_visit_start_s=float((longest_start[entered] + 1).mean() * dt) if entered.any() else None,
        inside_at_end=float(inside[-1].mean()),
        visits_per_trajectory=float(len(length) / inside.shape[1]),
        mean_visit_s=float(length.mean() * dt) if len(length) else 0.0,
        visits_ended=int(ended.sum()),
        ends_with_angles_inside=float((~failing[:, :links].any(axis=1)).mean()) if ended.any() else None,
        **{f"end_fails_{n}": float(failing[:, i].mean()) if ended.any() else None for i, n in enumerate(names)},
        **{
            f"median_abs_{n}_upright_outside": float(np.median(speeds[:, i])) if len(speeds) else None
            for i, n in enumerate(speed_names)
        },
        mean_full_turns_link1=float(full_turns(np.cumsum(qpos[..., list(task.hinge_dofs)], axis=-1)[..., 0]).mean()),
    )
    return result


def checkpoints_of(run_dir: str) -> List[str]:
    """best.pt (if any) and the latest model_<it>.pt of a run folder (main replays an iteration once)."""
    best = os.path.join(run_dir, "checkpoints", "best.pt")
    return [p for p in (best if os.path.isfile(best) else None, latest_checkpoint(run_dir)) if p]


def default_runs() -> List[str]:
    runs = []
    for path in sorted(glob.glob(os.path.join(ROOT, "results", "long", "*", "config.json"))):
        with open(path) as f:
            cfg = json.load(f)
        if cfg["task"] in PLANAR_TASKS and cfg["beta"] == 0 and cfg["obs"] == "full":
            runs.append(os.path.dirname(path))
    return runs


def number(x, digits=3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


COLUMNS = (  # (header, cell of a row of main's)
    ("run", lambda r: r["run"]),
    ("checkpoint", lambda r: r["checkpoint"]),
    ("iteration", lambda r: str(r["iteration"])),
    ("= eval.jsonl", lambda r: "yes" if r["equals_eval_jsonl"] else "no"),
    ("success", lambda r: number(r["diagnosis"]["success_rate"])),
    ("dwell (s)", lambda r: number(r["diagnosis"]["dwell"], 2)),
    ("occupancy", lambda r: number(r["diagnosis"]["occupancy"])),
    ("upright share", lambda r: number(r["diagnosis"]["upright_share"])),
    ("upright dwell (s)", lambda r: number(r["diagnosis"]["upright_dwell"], 2)),
    ("inside C when upright", lambda r: number(r["diagnosis"]["inside_share_of_upright"])),
    ("first entry (s)", lambda r: number(r["diagnosis"]["first_entry_s"], 2)),
    ("longest visit starts (s)", lambda r: number(r["diagnosis"]["longest_visit_start_s"], 2)),
    ("inside at the end", lambda r: number(r["diagnosis"]["inside_at_end"])),
    ("visits / trajectory", lambda r: number(r["diagnosis"]["visits_per_trajectory"], 1)),
    ("mean visit (s)", lambda r: number(r["diagnosis"]["mean_visit_s"], 2)),
    ("visit ends with angles inside", lambda r: number(r["diagnosis"]["ends_with_angles_inside"], 2)),
    (
        "visit ends: speed conditions failing",
        lambda r: ", ".join(f"{n} {number(r['diagnosis'][f'end_fails_{n}'], 2)}" for n in r["speed_names"]),
    ),
    (
        "median speeds, upright outside C",
        lambda r: ", ".join(
            f"{n} {number(r['diagnosis'][f'median_abs_{n}_upright_outside'], 2)}" for n in r["speed_names"]
        ),
    ),
    ("full turns of link 1 / episode", lambda r: number(r["diagnosis"]["mean_full_turns_link1"], 1)),
)


def table_md(rows: List[dict]) -> str:
    lines = ["| " + " | ".join(h for h, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(r) for _, cell in COLUMNS) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def check_runs(args: Args) -> List[Tuple[str, dict]]:
    """(run folder, config) of each run to replay; ConfigError (one line) on bad input."""
    if args.threads < 1:
        raise ConfigError(f"--threads {args.threads}: must be at least 1")
    runs = args.runs or default_runs()
    if not runs:
        raise ConfigError("no run given and no beta = 0, full-observation planar run in results/long/")
    checked = []
    for run_dir in runs:
        try:
            with open(os.path.join(run_dir, "config.json")) as f:
                cfg = json.load(f)
            task = cfg["task"]
        except (OSError, ValueError, KeyError, TypeError):
            raise ConfigError(
                f"--runs {run_dir}: not a ppo_stabilize.py run folder (no readable config.json)"
            ) from None
        if task not in PLANAR_TASKS or cfg["obs"] != "full":
            raise ConfigError(
                f"--runs {run_dir}: task {task!r}, observation {cfg['obs']!r}; allowed: a full-observation run of "
                + ", ".join(PLANAR_TASKS)
            )
        if not checkpoints_of(run_dir):
            raise ConfigError(f"--runs {run_dir}: no checkpoints/best.pt or model_<it>.pt")
        checked.append((run_dir, cfg))
    return checked


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    try:
        runs = check_runs(args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rows, replayed = [], set()
    for run_dir, cfg in runs:
        task = ps.task_of(cfg)
        for path in checkpoints_of(run_dir):
            ckpt = ps.load_checkpoint(path, cfg, flag="checkpoint")
            if (run_dir, ckpt["iteration"]) in replayed:
                continue  # the latest checkpoint is the best one
            replayed.add((run_dir, ckpt["iteration"]))
            qpos, qvel, success, counted = replay(cfg, ckpt, args.threads)
            diagnosis = diagnose(task, qpos, qvel, success, counted, 1.0 / task.control_hz)
            recorded = recorded_evaluation(run_dir, ckpt["iteration"])
            same = recorded is not None and all(recorded[k] == diagnosis[k] for k in ("success_rate", "dwell"))
            rows.append(
                dict(
                    run=os.path.basename(os.path.abspath(run_dir)),
                    checkpoint=os.path.basename(path),
                    iteration=ckpt["iteration"],
                    equals_eval_jsonl=same,
                    speed_names=condition_names(task)[len(task.hinge_dofs) :],
                    diagnosis=diagnosis,
                )
            )
            verdict = "identical" if same else "differs"
            print(f"{rows[-1]['run']} {rows[-1]['checkpoint']} (iteration {ckpt['iteration']}): eval.jsonl {verdict}")
    os.makedirs(args.out, exist_ok=True)
    text = table_md(rows)
    atomic_write_json(rows, os.path.join(args.out, "hold_diagnosis.json"))
    with open(os.path.join(args.out, "table.md.tmp"), "w") as f:
        f.write(text)
    os.replace(os.path.join(args.out, "table.md.tmp"), os.path.join(args.out, "table.md"))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
