"""Parity of the MuJoCo Warp backend (ppo_stabilize_warp.py) with the C backend, per task, on a Warp device: prints
the figures (one JSON line per task), which tests/test_warp.py asserts on Warp's CPU device and
benchmarks/gpu_check.sh records on a GPU.

  python benchmarks/warp_parity.py --device cpu --num-envs 8
  python benchmarks/warp_parity.py --device cuda --num-envs 64 --out /tmp/gpu_check.jsonl

Per task, from the selection bank's first states advanced by one C control step at zero action (the humanoid's
feet start exactly on the floor, where float32 rounding decides whether a contact exists in the first step), and
one fixed sequence of uniform random actions:
  one_step_*     teacher forced: every step starts both backends from the C state (rounded to float32), so each
                 figure is the largest error of one control step (state, observation, r0 and e_v relative to
                 1 + |value|), plus how many success / termination flags differ
  free_*         free running: both backends from the same start, no resync, over --free-steps (chaotic tasks
                 diverge by float32 rounding; the planar swing-ups and the humanoid are given shorter horizons)
  run_to_run_*   the warp free run twice from the same start: the largest state difference between the two (0 on
                 the CPU device; on a GPU MuJoCo Warp's contact order and sums come from atomics, unless the env
                 runs its deterministic mode)
and for the humanoid, over --overflow-steps steps of random actions (it falls and is reset), the worlds-steps whose
contact or constraint buffer overflowed (must be 0), the falls, and the most contacts and constraint rows any world
used (MuJoCo Warp's Data counters after each control step's last substep) beside the buffer sizes WARP_SIZES.

TOLERANCES are the bounds tests/test_warp.py asserts on Warp's CPU device; failures(rec) lists the figures of one
record that exceed them (benchmarks/gpu_check.sh asserts the same on a GPU).
"""

import json
import sys
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import torch

import ppo_stabilize as ps
from stabilize_utils.arrays import to_numpy

# free-running horizons: the planar swing-ups are chaotic; random thrust crashes the quadcopter by step ~20, and its
# tumbling impacts on the floor then amplify float32 rounding (its contact steps are in the one-step figures)
FREE_STEPS = dict(acrobot=30, pendubot=30, cartpole=30, double_cartpole=30, quadcopter=20, humanoid=10)  # else 100


# Bounds on the figures, relative to 1 + |value| (tests/test_warp.py's docstring says why each is what it is). The
# humanoid's one-step figures have contact events, so only its 95 % quantile and their share are bounded.
TOLERANCES = dict(
    one_step_state=1e-3,
    one_step_obs=1e-3,
    one_step_state_q95=1e-5,
    one_step_r0=1e-4,
    one_step_e_v=1e-4,
    free_state=1e-3,
    free_r0=1e-3,
)
HUMANOID_TOLERANCES = {
    "one_step_state_q95": 1e-4,
    "one_step_state_above_1e-4": 0.05,
    "one_step_r0": 1e-2,
    "free_state": 1e-3,
    "free_r0": 1e-3,
}
SUCCESS_FLIP_RATE = 2 / 800  # success flags that differ per world-step (states within rounding of a threshold)


def failures(rec: dict) -> list:
    """The figures of one record (a task's JSON line) beyond TOLERANCES, as 'name value > bound' strings."""
    bounds = HUMANOID_TOLERANCES if rec["task"] == "humanoid" else TOLERANCES
    out = []
    for key, bound in bounds.items():
        if key in rec and (rec[key] is None or not rec[key] <= bound):  # null (NaN in the figures) fails too
            out.append(f"{key} {rec[key]:.3g} > {bound:g}" if rec[key] is not None else f"{key} null")
    if rec.get("one_step_terminated_flips", 0) > 0:
        out.append(f"one_step_terminated_flips {rec['one_step_terminated_flips']} > 0")
    world_steps = rec["num_envs"] * rec["steps"]
    if rec.get("one_step_success_flips", 0) > SUCCESS_FLIP_RATE * world_steps:
        out.append(f"one_step_success_flips {rec['one_step_success_flips']} > {SUCCESS_FLIP_RATE * world_steps:g}")
    if rec.get("overflowed", 0) > 0 or rec.get("diverged", 0) > 0:
        out.append(f"humanoid overflowed {rec['overflowed']} / diverged {rec['diverged']} world-steps (must be 0)")
    return out


@dataclass
class Args:
    tasks: Tuple[ps.TaskName, ...] = tuple(ps.TASKS)
    """tasks to compare"""
    device: str = "cpu"
    """Warp and torch device of the warp backend: cpu, cuda, cuda:1"""
    num_envs: int = 8
    """worlds per backend"""
    steps: int = 100
    """teacher-forced control steps"""
    overflow_steps: int = 600
    """humanoid steps of random actions for the overflow count"""
    out: Optional[str] = None
    """also append the JSON lines to this file"""
    skip_parity: bool = False
    """only the humanoid's overflow and buffer-use figures (the 4096-world run of gpu_check.sh)"""
    deterministic: bool = False
    """run the warp env in MuJoCo Warp's deterministic mode"""


def env_pair(name: str, num_envs: int, device="cpu", **warp_options):
    """The C and the warp environment of task `name`, num_envs copies each."""
    import ppo_stabilize_warp as pw

    task = ps.TASKS[name]
    c_env = ps.StabilizeVecEnv(task, num_envs, sim_threads=1)
    return c_env, pw.WarpVecEnv(task, num_envs, device=device, **warp_options)


def random_actions(seed: int, steps: int, num_envs: int, nu: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (steps, num_envs, nu)).astype(np.float32)


def state_of(env) -> np.ndarray:
    """(qpos, qvel) of every world as float64 numpy, from either backend."""
    if env.torch_arrays:
        return torch.cat([env.qpos, env.qvel], 1).double().cpu().numpy()
    return env.state[:, 1 : 1 + env.model.nq + env.model.nv].copy()


def relative_errors(got, expected) -> np.ndarray:
    """|got - expected| / (1 + |expected|), per world (the largest over the world's components)."""
    err = np.abs(to_numpy(got) - expected) / (1.0 + np.abs(expected))
    return err.reshape(len(err), -1).max(axis=1)


def relative_error(got, expected) -> float:
    return float(relative_errors(got, expected).max())


def start(c_env, w_env):
    """Both envs at the bank's first states after one C control step at zero action."""
    c_env.reset_to(*ps.start_bank(c_env.task, c_env.num_envs))
    c_env.step(np.zeros((c_env.num_envs, c_env.model.nu)))
    c_env.episode_step[:] = 0
    w_env.restore(c_env.snapshot())


def one_step_errors(c_env, w_env, steps: int, seed: int = 0) -> dict:
    """Largest one-step errors; for the state also the 95 % quantile over world-steps and the fraction above 1e-4
    (contact events: a state within rounding of a contact's activation distance makes a contact in one backend
    only, and the step's velocities then differ by O(1))."""
    start(c_env, w_env)
    errors = {key: [] for key in ("state", "obs", "r0", "e_v")}
    flips = dict(one_step_success_flips=0, one_step_terminated_flips=0)
    for action in random_actions(seed, steps, c_env.num_envs, c_env.model.nu):
        w_env.restore(c_env.snapshot())
        c_obs, _, c_term, _, c_info = c_env.step(action)
        w_obs, _, w_term, _, w_info = w_env.step(torch.as_tensor(action, device=w_env.device))
        errors["state"].append(relative_errors(torch.as_tensor(state_of(w_env)), state_of(c_env)))
        errors["obs"].append(relative_errors(w_obs, c_obs))
        errors["r0"].append(relative_errors(w_info["r0"], c_info["r0"]))
        errors["e_v"].append(relative_errors(w_info["e_v"], c_info["e_v"]))
        flips["one_step_success_flips"] += int((to_numpy(w_info["success"]) != c_info["success"]).sum())
        flips["one_step_terminated_flips"] += int((to_numpy(w_term) != c_term).sum())
    rec = {f"one_step_{key}": float(np.max(values)) for key, values in errors.items()}
    state = np.concatenate(errors["state"])
    rec["one_step_state_q95"] = float(np.quantile(state, 0.95))
    rec["one_step_state_above_1e-4"] = float((state > 1e-4).mean())
    return {**rec, **flips}


def free_running_errors(c_env, w_env, steps: int, seed: int = 1) -> dict:
    start(c_env, w_env)
    worst_state = worst_r0 = 0.0
    for action in random_actions(seed, steps, c_env.num_envs, c_env.model.nu):
        _, _, _, _, c_info = c_env.step(action)
        _, _, _, _, w_info = w_env.step(torch.as_tensor(action, device=w_env.device))
        worst_state = max(worst_state, relative_error(torch.as_tensor(state_of(w_env)), state_of(c_env)))
        worst_r0 = max(worst_r0, relative_error(w_info["r0"], c_info["r0"]))
    return dict(free_steps=steps, free_state=worst_state, free_r0=worst_r0)


def run_to_run(w_env, steps: int, seed: int = 1) -> dict:
    """The warp env's free run from one start, twice: the largest state difference between the runs (bitwise
    identical: 0)."""
    w_env.reset_to(*ps.start_bank(w_env.task, w_env.num_envs))
    snap, runs = w_env.snapshot(), []  # the same autoreset draws too
    for _ in range(2):
        w_env.restore(snap)
        states = []
        for action in random_actions(seed, steps, w_env.num_envs, w_env.model.nu):
            w_env.step(torch.as_tensor(action, device=w_env.device))
            states.append(state_of(w_env))
        runs.append(np.stack(states))
    diff = np.abs(runs[0] - runs[1])
    return dict(
        run_to_run_state=float(np.nan_to_num(diff, nan=np.inf).max()), run_to_run_identical=bool(diff.max() == 0)
    )


def buffer_use(w_env) -> Tuple[int, int, int]:
    """(contacts of all worlds, most contacts of one world, most constraint rows of one world) in MuJoCo Warp's
    Data now (after the last substep)."""
    import warp as wp

    d = w_env.warp_data
    total = int(wp.to_torch(d.nacon)[0])
    worlds = wp.to_torch(d.contact.worldid)[: min(total, d.naconmax)].long()
    per_world = int(torch.bincount(worlds, minlength=1).max()) if total else 0
    return total, per_world, int(wp.to_torch(d.nefc).max())


def overflow_count(w_env, steps: int, seed: int = 2) -> dict:
    """Worlds x steps with a full contact or constraint buffer, falls and divergences over random actions, and the
    most contacts and constraint rows seen (after each control step's last substep)."""
    import ppo_stabilize_warp as pw

    w_env.reset(seed=seed)
    before, falls, diverged = int(w_env.overflow_total), 0, 0
    most = [0, 0, 0]
    for action in random_actions(seed, steps, w_env.num_envs, w_env.model.nu):
        _, _, terminated, _, info = w_env.step(torch.as_tensor(action, device=w_env.device))
        falls += int(terminated.sum())
        diverged += int(info["diverged"].sum())
        most = [max(a, b) for a, b in zip(most, buffer_use(w_env))]
    nconmax, njmax = pw.WARP_SIZES[w_env.task.name]
    return dict(
        overflow_steps=steps,
        overflow_worlds=w_env.num_envs,
        overflowed=int(w_env.overflow_total) - before,
        falls=falls,
        diverged=diverged,
        max_contacts_all_worlds=most[0],
        max_contacts_per_world=most[1],
        max_nefc_per_world=most[2],
        nconmax=nconmax,
        njmax=njmax,
        naconmax=int(w_env.warp_data.naconmax),
    )


def strict_json(rec: dict) -> str:
    """One record as strict JSON: a figure that is NaN or infinite (a diverged world) becomes null."""
    clean = {k: None if isinstance(v, float) and not np.isfinite(v) else v for k, v in rec.items()}
    return json.dumps(clean, allow_nan=False)


def main(argv=None) -> int:
    args = ps.parse_cli(Args, argv)
    import ppo_stabilize_warp

    try:  # a device the warp backend can run on (CUDA torch, driver, GPU), or one line naming what is missing
        ppo_stabilize_warp.check_device(args.device)
    except ps.ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for name in args.tasks:
        c_env, w_env = env_pair(name, args.num_envs, args.device, deterministic=args.deterministic)
        rec = dict(task=name, device=args.device, num_envs=args.num_envs, steps=args.steps)
        rec.update(deterministic=args.deterministic)
        if not args.skip_parity:
            rec.update(one_step_errors(c_env, w_env, args.steps))
            rec.update(free_running_errors(c_env, w_env, FREE_STEPS.get(name, 100)))
            rec.update(run_to_run(w_env, FREE_STEPS.get(name, 100)))
        if name == "humanoid":
            rec.update(overflow_count(w_env, args.overflow_steps))
        rec["failures"] = failures(rec)
        line = strict_json(rec)
        print(line, flush=True)
        if args.out:
            with open(args.out, "a") as f:
                f.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
