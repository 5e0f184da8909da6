"""Throughput of a task, same model and thread count throughout (a benchmark that prints figures, not a test).

  python benchmarks/throughput.py --task cartpole --num-envs 128
  python benchmarks/throughput.py --all-tasks --threads 2 --out results/speed/after.jsonl --markdown

(--markdown prints table rows.) The speed table of docs/ppo_stabilize.md is a before/after comparison, on one idle
machine, into empty files, then `python benchmarks/compare.py BEFORE.jsonl AFTER.jsonl`: copy this script into an
export of the older commit and run both, task by task, alternating:

  mkdir /tmp/before && git archive BEFORE_COMMIT | tar -x -C /tmp/before
  cp benchmarks/throughput.py /tmp/before/benchmarks/
  for t in cartpole acrobot pendubot double_cartpole quadcopter franka humanoid; do
    (cd /tmp/before && PYTHONPATH=. python benchmarks/throughput.py --task $t --threads 2 --out /tmp/before.jsonl)
    python benchmarks/throughput.py --task $t --threads 2 --out /tmp/after.jsonl
  done

(PYTHONPATH=.: the export's ppo_stabilize.py, not the installed repository's. The older ppo_stabilize.py needs
train()'s on_iteration hook, which times the training; an env without the physics timer gives train_physics_us NaN.)

Figures, in control steps per second (one control step = the task's physics substeps):
  raw_long   mujoco.rollout physics alone, zero control, one call of many steps (upper bound: no call overhead)
  raw_step   mujoco.rollout physics alone, zero control, one call per control step (what an RL loop must do)
  env        StabilizeVecEnv.step with zero actions: physics + observations, rewards, success, resets
  train      end-to-end PPO SPS of ppo_stabilize.py (rollout with the policy + GAE + update), its own SPS column
and, in microseconds per control step of all envs, the MuJoCo call inside training (train_physics_us, the training
env's own timer over the timed iterations) beside raw_step's call (raw_step_us). Training's policy moves the bodies,
so its physics may legitimately cost more than zero control (a cart at its rail limit adds a constraint). raw_step
calls mujoco.rollout's own thread pool back to back; the env's PhysicsThreads (ppo_stabilize.py) is another way to
make the same call. update_s is ppo_update's time per training iteration, and train_over_env_bound = (one
iteration's env steps at env_sps) / (those + update_s): the train/env ratio training would have if its rollout cost
nothing but the env's steps, the ceiling the update alone sets.

The four measurements are interleaved, raw_long, raw_step, env, train, raw_long, ..., --repeats times, so that a
change in machine load hits all of them alike; each figure is the median of the repeats, with its spread
(max - min) / median. Ratios: env/raw_step, env/raw_long, train/env, train_physics/raw_step, train/env bound. One
JSON line per task is printed last (and appended to --out).

--sim warp --device D measures the MuJoCo Warp backend (ppo_stabilize_warp.py) the same way: raw_long is
mujoco_warp.step replayed for all the substeps (a one-substep CUDA graph on a GPU), raw_step the env's physics call
once per control step (its CUDA graph of all the substeps), env WarpVecEnv.step, train ppo_stabilize.py --sim warp
--device D; the device is synchronized at the ends of every timed section. On a GPU the CPU-only figures are left
out of the record: train_physics_us (the training loop never waits for the device, so its timer sees only the
launches), its ratio, and mj_step_us (a per-thread cost: the CPU thread count means nothing there).

--preset picks the training measurement's network and rollout (ppo_stabilize.py's presets; the record's `preset`):
the default 'cpu' is the model of the committed CPU runs, 'paper' the model of Tables 5-6 that a GPU run trains.
The JSON lines are strict JSON (a figure that cannot be had is null, never NaN).

  python benchmarks/throughput.py --all-tasks --sim warp --device cuda --num-envs 4096 --preset paper --out w.jsonl
"""

import contextlib
import csv
import importlib.metadata
import io
import json
import math
import os
import platform
import tempfile
import time
from dataclasses import dataclass
from typing import Optional

import mujoco
import numpy as np
import torch
import tyro
from mujoco import rollout as mj_rollout

import ppo_stabilize as ps
from stabilize_utils.cli import refuse


@dataclass
class Args:
    task: str = "cartpole"
    """task name from ppo_stabilize.TASKS"""
    all_tasks: bool = False
    """measure every task of ppo_stabilize.TASKS, one after the other (--task is ignored)"""
    num_envs: int = 128
    """parallel environments"""
    threads: Optional[int] = None
    """MuJoCo rollout threads and torch threads; None = all cores"""
    steps: int = 600
    """control steps per raw and env measurement"""
    train_iterations: int = 4
    """PPO iterations per training measurement (the first one is not timed)"""
    train_num_steps: Optional[int] = None
    """rollout length of the training measurement (None: the preset's 600)"""
    repeats: int = 3
    """interleaved repetitions of the four measurements; figures are their medians"""
    out: Optional[str] = None
    """also append the JSON line(s) to this file"""
    markdown: bool = False
    """also print speed-table rows (docs/ppo_stabilize.md, Speed)"""
    sim: ps.SimBackend = "mujoco"
    """physics backend: 'mujoco' (C, CPU threads) or 'warp' (MuJoCo Warp on --device)"""
    device: str = "cpu"
    """torch (and, with --sim warp, Warp) device: cpu, cuda, cuda:1"""
    preset: ps.Preset = "cpu"
    """ppo_stabilize.py preset of the training measurement (its network and rollout): 'paper' for the GPU figures"""
    compile_env: bool = False
    """--sim warp: the env's post-physics step through torch.compile (ppo_stabilize.py --compile-env True)"""
    compile: bool = False
    """also time training with ppo_stabilize.py --compile True, interleaved with the eager training measurement:
    train_compiled_sps, update_compiled_s and their ratios to the eager figures"""


def train_once(
    task: str,
    num_envs: int,
    threads: int,
    iterations: int,
    backend=("--sim", "mujoco"),
    num_steps=None,
    preset: str = "cpu",
    compile: bool = False,
):
    """ppo_stabilize's own training loop in this process: (mean SPS column, MuJoCo call seconds per control step,
    ppo_update seconds per iteration, the config), over the iterations after the first (which, with compile, also
    compiles)."""
    physics, update_s = [], []  # the training env's seconds inside MuJoCo per rollout; ppo_update's per iteration

    def timed(trace: ps.IterationTrace):
        physics.append(trace.physics_s)  # NaN: an env without the physics timer
        update_s.append(trace.update_s)

    with tempfile.TemporaryDirectory() as tmp:
        argv = [
            "--task",
            task,
            "--num-envs",
            str(num_envs),
            "--iterations",
            str(iterations),
            "--checkpoint-interval",
            str(10**9),
            "--runs-dir",
            tmp,
            "--no-progress",
            "--sim-threads",
            str(threads),
            "--torch-threads",
            str(threads),
            "--eval-bank-size",
            "1",
            "--preset",
            preset,
            *backend,
        ] + ([] if num_steps is None else ["--num-steps", str(num_steps)])
        if compile:
            argv += ["--compile", "True"]
            torch._dynamo.reset()  # a fresh agent each time: no guard failures piling up to dynamo's recompile limit
        train_args = tyro.cli(ps.Args, args=argv)
        cfg = ps.resolve_config(train_args)
        run = ps.Runtime.of(train_args)
        run_dir, _, _ = ps.prepare_run(run, cfg)
        with contextlib.redirect_stdout(io.StringIO()):
            ps.train(run, cfg, run_dir, None, on_iteration=timed)
        with open(os.path.join(run_dir, "metrics.csv")) as f:
            rows = list(csv.DictReader(f))
    sps = float(np.mean([float(r["sps"]) for r in rows[1:]]))
    physics_per_step = float(np.mean(physics[1:])) / cfg["num_steps"]
    return sps, physics_per_step, float(np.mean(update_s[1:])), cfg


def train_compiled(samples: dict, task_name: str, N: int, threads: int, args: Args, backend):
    """One training measurement with --compile True, into samples (train_compiled_sps, update_compiled_s)."""
    sps, _, update_s, _ = train_once(
        task_name, N, threads, args.train_iterations, backend, args.train_num_steps, args.preset, compile=True
    )
    samples.setdefault("train_compiled_sps", []).append(sps)
    samples.setdefault("update_compiled_s", []).append(update_s)


def measure(task_name: str, args: Args) -> dict:
    threads = args.threads or os.cpu_count() or 1
    task, N, S = ps.TASKS[task_name], args.num_envs, args.steps
    env = ps.StabilizeVecEnv(task, N, sim_threads=threads)
    env.reset(seed=0)
    m, sub = env.model, env.substeps
    start = env.state.copy()
    datas = [mujoco.MjData(m) for _ in range(threads)]
    models = [m] * N
    pool = mj_rollout.Rollout(nthread=threads)
    ctrl_long = np.zeros((N, S * sub, m.nu))
    out_long = np.zeros((N, S * sub, env.nstate))
    sens_long = np.zeros((N, S * sub, m.nsensordata))
    ctrl = np.zeros((N, sub, m.nu))
    out = np.zeros((N, sub, env.nstate))
    sens = np.zeros((N, sub, m.nsensordata))
    zeros = np.zeros((N, m.nu))

    def raw_long():
        t = time.perf_counter()
        pool.rollout(
            models, datas, start, ctrl_long, skip_checks=True, nstep=S * sub, state=out_long, sensordata=sens_long
        )
        return time.perf_counter() - t

    def raw_step():
        s = start.copy()
        t = time.perf_counter()
        for _ in range(S):
            pool.rollout(models, datas, s, ctrl, skip_checks=True, nstep=sub, state=out, sensordata=sens)
            s[:] = out[:, -1]
        return time.perf_counter() - t

    def env_step():
        env.reset(seed=0)
        t = time.perf_counter()
        for _ in range(S):
            env.step(zeros)
        return time.perf_counter() - t

    samples = {k: [] for k in ("raw_long_sps", "raw_step_sps", "env_sps", "train_sps", "train_physics_us", "update_s")}
    for _ in range(args.repeats):  # interleaved: a load change hits every figure alike
        samples["raw_long_sps"].append(N * S / raw_long())
        samples["raw_step_sps"].append(N * S / raw_step())
        samples["env_sps"].append(N * S / env_step())
        sps, physics_s, update_s, cfg = train_once(
            task_name, N, threads, args.train_iterations, num_steps=args.train_num_steps, preset=args.preset
        )
        samples["train_sps"].append(sps)
        samples["train_physics_us"].append(physics_s * 1e6)
        samples["update_s"].append(update_s)
        if args.compile:
            train_compiled(samples, task_name, N, threads, args, ("--sim", "mujoco"))
    pool.close()
    env.close()

    return derived(record(task_name, N, threads, sub, args, cfg), samples)


def measure_warp(task_name: str, args: Args) -> dict:
    """measure() for the MuJoCo Warp backend on args.device (see the module docstring)."""

    import ppo_stabilize_warp as pw

    threads = args.threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    device = torch.device(args.device)
    task, N, S = ps.TASKS[task_name], args.num_envs, args.steps
    env = pw.WarpVecEnv(task, N, device=device, compile_env=args.compile_env)
    env.reset(seed=0)
    import mujoco_warp as mjw
    import warp as wp

    sub = env.substeps
    start_qpos, start_qvel = env.qpos.clone(), env.qvel.clone()
    zeros = torch.zeros((N, env.model.nu), device=device)

    def sync():
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    def restart():
        env.qpos.copy_(start_qpos)
        env.qvel.copy_(start_qvel)
        env.ctrl.zero_()
        sync()

    graph = None
    if device.type == "cuda":  # one substep as a CUDA graph: outside a graph the solver loop syncs every iteration
        graph = pw.capture_graph(wp, env.wp_device, lambda: mjw.step(env.warp_model, env.warp_data))
    if graph is not None:

        def one_substep():
            wp.capture_launch(graph)
    else:

        def one_substep():
            with wp.ScopedDevice(env.wp_device):
                mjw.step(env.warp_model, env.warp_data)

    def raw_long():
        restart()
        t = time.perf_counter()
        for _ in range(S * sub):
            one_substep()
        sync()
        return time.perf_counter() - t

    def raw_step():
        restart()
        t = time.perf_counter()
        for _ in range(S):
            env.step_physics()
        sync()
        return time.perf_counter() - t

    def env_step():
        env.reset(seed=0)
        sync()
        t = time.perf_counter()
        for _ in range(S):
            env.step(zeros)
        sync()
        return time.perf_counter() - t

    samples = {k: [] for k in ("raw_long_sps", "raw_step_sps", "env_sps", "train_sps", "train_physics_us", "update_s")}
    backend = ("--sim", "warp", "--device", args.device) + (("--compile-env", "True") if args.compile_env else ())
    for _ in range(args.repeats):
        samples["raw_long_sps"].append(N * S / raw_long())
        samples["raw_step_sps"].append(N * S / raw_step())
        samples["env_sps"].append(N * S / env_step())
        sps, physics_s, update_s, cfg = train_once(
            task_name, N, threads, args.train_iterations, backend, args.train_num_steps, args.preset
        )
        samples["train_sps"].append(sps)
        samples["train_physics_us"].append(physics_s * 1e6)
        samples["update_s"].append(update_s)
        if args.compile:
            train_compiled(samples, task_name, N, threads, args, backend)
    env.close()
    rec = record(task_name, N, threads, sub, args, cfg)
    rec.update(
        sim="warp",
        device=str(device),
        device_name=torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor(),
        mujoco_warp=importlib.metadata.version("mujoco-warp"),
        warp=wp.config.version,
        cuda_graph=env._graph is not None,  # False: eager (CPU device, or no memory pool)
        compile_env=args.compile_env,
    )
    return for_device(derived(rec, samples), device)


# figures that mean something only where the physics runs on CPU threads (module docstring)
CPU_ONLY = ("mj_step_us", "train_physics_us", "train_physics_spread", "train_physics_over_raw_step")


def for_device(rec: dict, device) -> dict:
    """The record without its CPU-only figures when the physics ran on a GPU."""
    return {k: v for k, v in rec.items() if k not in CPU_ONLY} if str(device).startswith("cuda") else rec


def record(task_name: str, N: int, threads: int, substeps: int, args: Args, cfg: dict) -> dict:
    """The settings of one measurement, the first fields of its JSON line."""
    return dict(
        task=task_name,
        preset=args.preset,
        num_envs=N,
        threads=threads,
        substeps=substeps,
        steps=args.steps,
        repeats=args.repeats,
        train_num_steps=cfg["num_steps"],
        train_hidden=cfg["hidden"],
        train_iterations=args.train_iterations,
        compile=args.compile,
        machine=f"{platform.machine()} {os.cpu_count()} cores",
        mujoco=mujoco.__version__,
    )


def derived(rec: dict, samples: dict) -> dict:
    """Medians, spreads and ratios of the samples, into rec."""
    N, S, sub = rec["num_envs"], rec["steps"], rec["substeps"]
    for key, values in samples.items():
        rec[key] = float(np.median(values))
        name = key.rsplit("_", 1)[0]  # raw_step_sps -> raw_step, train_physics_us -> train_physics, update_s -> update
        rec[name + "_spread"] = float((max(values) - min(values)) / rec[key])
    rec["mj_step_us"] = N * S / rec["raw_long_sps"] / (N * S * sub) * 1e6 * rec["threads"]
    rec["raw_step_us"] = 1e6 / rec["raw_step_sps"] * N  # one per-step call of all N envs
    rec["env_over_raw_step"] = rec["env_sps"] / rec["raw_step_sps"]
    rec["env_over_raw_long"] = rec["env_sps"] / rec["raw_long_sps"]
    rec["train_over_env"] = rec["train_sps"] / rec["env_sps"]
    rec["train_physics_over_raw_step"] = rec["train_physics_us"] / rec["raw_step_us"]
    # the ceiling of train/env that the update alone leaves: one iteration's env steps over those plus the update
    env_s = N * rec["train_num_steps"] / rec["env_sps"]
    rec["train_over_env_bound"] = env_s / (env_s + rec["update_s"])
    if "train_compiled_sps" in rec:  # --compile: compiled over eager, medians of the interleaved repeats
        rec["train_compiled_over_eager"] = rec["train_compiled_sps"] / rec["train_sps"]
        rec["update_compiled_over_eager"] = rec["update_compiled_s"] / rec["update_s"]
    return rec


def fmt(value, spec: str) -> str:
    """A figure for the printout; '-' for one the record has not (a CPU-only figure on a GPU) or that is null."""
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def report(rec: dict):
    g = rec.get
    print(
        f"{rec['task']}: {rec['num_envs']} envs, preset {rec['preset']} (hidden {rec['train_hidden']}), "
        f"{rec['threads']} threads, {rec['substeps']} substeps per control step "
        f"(mj_step ~{fmt(g('mj_step_us'), '.2f')} us per thread), median of {rec['repeats']} (spread)"
    )
    for key in ("raw_long", "raw_step", "env", "train"):
        print(f"  {key + '_sps':13s} {rec[key + '_sps']:12,.0f} control steps/s   ({rec[key + '_spread']:.0%})")
    print(
        f"  physics call per control step: raw {rec['raw_step_us']:.0f} us, inside training "
        f"{fmt(g('train_physics_us'), '.0f')} us ({fmt(g('train_physics_spread'), '.0%')})"
    )
    print(
        f"  env/raw_step {rec['env_over_raw_step']:.2f}   env/raw_long {rec['env_over_raw_long']:.2f}   "
        f"train/env {rec['train_over_env']:.2f}   train physics/raw_step {fmt(g('train_physics_over_raw_step'), '.2f')}"
    )
    print(
        f"  ppo_update {rec['update_s']:.2f} s per iteration ({rec['update_spread']:.0%}): train/env could reach at "
        f"most {rec['train_over_env_bound']:.2f} even if the rollout cost nothing but the env's steps"
    )
    if "train_compiled_sps" in rec:
        print(
            f"  --compile: train_sps {rec['train_compiled_sps']:,.0f} ({rec['train_compiled_spread']:.0%}), "
            f"{rec['train_compiled_over_eager']:.2f}x eager; ppo_update {rec['update_compiled_s']:.2f} s, "
            f"{rec['update_compiled_over_eager']:.2f}x eager's time"
        )


def markdown_row(rec: dict) -> str:
    k = lambda x: f"{x / 1000:.0f}k" if x >= 20000 else f"{x / 1000:.1f}k"  # noqa: E731
    g = rec.get
    return (
        f"| {rec['task']} | {rec['threads']} | {fmt(g('mj_step_us'), '.3g')} | {k(rec['raw_long_sps'])} | "
        f"{k(rec['raw_step_sps'])} | {k(rec['env_sps'])} | {k(rec['train_sps'])} | "
        f"{rec['raw_step_us']:.0f} | {fmt(g('train_physics_us'), '.0f')} | {rec['env_over_raw_step']:.2f} | "
        f"{rec['env_over_raw_long']:.2f} | {rec['train_over_env']:.2f} | "
        f"{fmt(g('train_physics_over_raw_step'), '.2f')} |"
    )


def strict_json(rec: dict) -> str:
    """The record as strict JSON: NaN and infinities (a figure that cannot be had) become null."""
    clean = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in rec.items()}
    return json.dumps(clean, allow_nan=False)


def main(args: Args):
    tasks = list(ps.TASKS) if args.all_tasks else [args.task]
    if not args.all_tasks and args.task not in ps.TASKS:
        refuse(f"unknown task {args.task!r}; choose one of: {', '.join(ps.TASKS)}")
    if args.repeats < 1 or args.train_iterations < 2:
        refuse("--repeats must be >= 1 and --train-iterations >= 2 (the first iteration is not timed)")
    if args.sim == "warp":
        import ppo_stabilize_warp

        try:  # a device the warp backend can run on, or one line naming what is missing
            ppo_stabilize_warp.check_device(args.device)
        except ps.ConfigError as exc:
            refuse(str(exc))
    records = []
    for name in tasks:
        rec = measure_warp(name, args) if args.sim == "warp" else measure(name, args)
        report(rec)
        line = strict_json(rec)
        print(line)
        if args.out:
            with open(args.out, "a") as f:
                f.write(line + "\n")
        records.append(rec)
    if args.markdown:
        print(
            "| task | threads | mj_step (µs, per thread) | raw, one long call | raw, one call per control step | "
            "env step | training | physics call, raw (µs) | physics call in training (µs) | env / raw per-step | "
            "env / raw long | training / env | training physics / raw |"
        )
        print("|" + "---|" * 13)
        for rec in records:
            print(markdown_row(rec))


if __name__ == "__main__":
    main(tyro.cli(Args))
