# sweep.py: the paper's experiment grids as grids of ppo_stabilize.py runs, and the paper's figures from them.
#
# "Sufficiency of Zeroth-Order Reward Shaping for Policy Gradient in Stabilization Control" (paper.tex):
#   beta          Fig. 2  (fig:beta_sweep): dwell and success vs beta, full observation, per task
#   no-velocity   Fig. 3  (fig:no_obs): beta = 0, full vs no-velocity observation, per task
#   cap           Fig. 4  (fig:clipping_performance): Pendubot and Franka over beta, raw vs capped c = 4 (eq. 3)
#   completeness  Fig. 6  (fig:completeness): Franka Full vs Partial target over beta (dwell, success, P_pR, P_v)
#   report        the figures above, plus App. C (fig:training_curves_return / _loss): return and value loss per
#                 iteration, each seed smoothed by a centred 51-iteration moving average, mean +- std over seeds
#   collect       runs outside these grids (the physics checks, the planar beta = 0 runs): copy their records into a
#                 results folder and tabulate them per condition, mean +- std over seeds
#
#   python sweep.py beta --tasks cartpole pendubot --seeds 0 1 2      # local process pool
#   python sweep.py beta --iterations 100 --dry-run                   # what would run, and what is finished
#   python sweep.py cap --backend ray --address head-node:6379        # the same grid on a Ray cluster
#   python sweep.py report beta                                       # results/beta/fig2_beta.{csv,png}, ...
#   python sweep.py collect --runs-dir runs --out results/planar_beta0 --beta 0   # results/planar_beta0/table.md
#
# Every grid point is `python ppo_stabilize.py <flags> --sim-threads k --torch-threads k --no-progress`, the command
# a user runs, so a point is finished when ppo_stabilize.py would say so (same resolved config -> same run folder
# runs/<name>/ with its summary.json). Running the same grid command again skips finished points and resumes
# interrupted ones from their checkpoints. Each finished point leaves a small record to commit:
# results/<experiment>/<run name>/{summary.json, config.json, curves.csv}; `report` reads only those.
#
# Layout, top to bottom: Args (tyro subcommands) -> grid table -> grid expansion and checks -> one run (the same
# function on both backends) -> backends (local pool, Ray) -> records -> the grid loop (retries, progress, Ctrl-C)
# -> report (Figs. 2, 3, 4, 6 and App. C) -> main.
import concurrent.futures
import csv
import dataclasses
import json
import math
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Annotated, Dict, List, Literal, Optional, Tuple, Union, get_args

import numpy as np
import tyro

import ppo_stabilize

ROOT = os.path.dirname(os.path.abspath(__file__))
Backend = Literal["local", "ray"]
ExperimentName = Literal["beta", "no-velocity", "cap", "completeness"]  # the grids of GRIDS
BACKENDS = get_args(Backend)


@dataclass
class GridArgs:
    tasks: Optional[Tuple[ppo_stabilize.TaskName, ...]] = None
    """tasks to run (None: the experiment's tasks, see the grid table)"""
    betas: Optional[Tuple[float, ...]] = None
    """velocity-penalty weights beta (None: the experiment's grid, see the grid table)"""
    seeds: Tuple[int, ...] = (0, 1, 2, 3, 42)
    """training seeds (the paper's five)"""
    preset: ppo_stabilize.Preset = "cpu"
    """ppo_stabilize.py --preset of every run: 'cpu' (2-core budgets) or 'paper' (Tables 5-6, 4096 envs x 600 steps)"""
    iterations: Optional[int] = None
    """override the preset's PPO iterations of every run (enters the run's config and name)"""
    num_envs: Optional[int] = None
    """override the preset's parallel environments of every run (enters the run's config and name)"""
    num_steps: Optional[int] = None
    """override the preset's rollout steps per iteration of every run (enters the run's config and name)"""
    checkpoint_interval: Optional[int] = None
    """override the preset's checkpoint + evaluation interval of every run (enters the run's config and name)"""
    eval_bank_size: Optional[int] = None
    """override the evaluation bank size of every run (enters the run's config and name; the paper uses 128)"""
    backend: Backend = "local"
    """'local': a process pool on this machine; 'ray': each run is a Ray task (see --address)"""
    address: Optional[str] = None
    """Ray cluster to join (--backend ray): host:port of the head, ray://host:port (Ray Client), or 'auto' (the
    cluster started here by `ray start`); None starts a private Ray instance on this machine"""
    jobs: Optional[int] = None
    """runs at once (None: local, CPU cores // --threads-per-run; ray, every run submitted, Ray schedules them)"""
    threads_per_run: int = 1
    """MuJoCo and torch threads of each run (also OMP_NUM_THREADS); the CPUs a Ray task asks for"""
    gpus_per_run: float = 0.0
    """GPUs a Ray task asks for (fractions share a GPU); use with --device cuda"""
    device: str = "cpu"
    """torch device of every run (ppo_stabilize.py --device; not part of the run's config)"""
    retries: int = 2
    """a crashed run is started again up to this many times in one sitting, while the others go on"""
    runs_dir: str = "runs"
    """run folders (checkpoints, logs; not committed); a relative path is taken from the current folder (with
    --backend ray: from the repository's folder on each worker)"""
    results_dir: str = "results"
    """committed records: <results-dir>/<experiment>/<run name>/; a relative path is taken from the current folder"""
    dry_run: bool = False
    """list the grid points, which are finished and the commands of the others; run and write nothing"""
    progress: bool = True
    """show a progress bar over the grid (done / failed / running / left, ETA)"""
    script: str = "ppo_stabilize.py"
    """expert/testing: the training script run for each point (same flags as ppo_stabilize.py; tests use a
    stand-in that fails once)"""


@dataclass
class Beta(GridArgs):
    """Fig. 2: a beta grid per task, full observation (default: every task, beta in 0, 0.01, 0.1, 1, 10)."""


@dataclass
class NoVelocity(GridArgs):
    """Fig. 3: beta = 0, full vs no-velocity observation, per task (default: every task)."""


@dataclass
class Cap(GridArgs):
    """Fig. 4 / eq. 3: Pendubot and Franka over the beta grid, raw vs capped velocity error (c = 4)."""


@dataclass
class Completeness(GridArgs):
    """Fig. 6: Franka Full vs Partial target over beta in 0, 1e-3, 0.01, 0.1, 1 (needs --franka-target)."""


@dataclass
class Report:
    """Aggregate the records of one experiment into CSV, markdown and PNG figures like the paper's."""

    experiment: tyro.conf.Positional[ExperimentName]
    """the grid whose records to report"""
    results_dir: str = "results"
    """folder holding <experiment>/<run name>/ records; a relative path is taken from the current folder"""
    smooth: int = 51
    """App. C: centred moving-average window over iterations (odd; the paper's 51)"""
    iterations: Optional[int] = None
    """use only records with this many iterations (when records of several budgets exist for one point)"""
    preset: Optional[ppo_stabilize.Preset] = None
    """use only records of this ppo_stabilize.py --preset"""
    seeds: Optional[Tuple[int, ...]] = None
    """use only records of these seeds (e.g. 0 1 2, leaving out the seed-42 probe runs that share a folder)"""


@dataclass
class Collect:
    """Copy the records of runs outside the grids (e.g. runs/<name>/) into a results folder and tabulate them: per
    condition (task with its --speed-limit / --cart-damping variant, plus beta, observation and cap where those are
    kept apart), the seeds, final and best success and dwell (mean +- population std over seeds) and wall-clock."""

    runs_dir: Tuple[str, ...] = ("runs",)
    """folders holding run folders (ppo_stabilize.py's, or committed records with a summary.json each)"""
    name_prefix: Tuple[str, ...] = ()
    """keep runs whose folder name starts with one of these strings (none: every name)"""
    seeds: Optional[Tuple[int, ...]] = None
    """keep runs with these seeds (None: every seed)"""
    out: str = "results/planar_beta0"
    """results folder to write: <out>/<run name>/ (copied records), table.md, table.json"""
    beta: Optional[float] = 0.0
    """keep runs with this beta (None: every beta, each its own row)"""
    obs: Literal["full", "no-velocity", "any"] = "full"
    """keep runs with this observation mode ('any': every mode, each its own row)"""
    preset: ppo_stabilize.Preset = "cpu"
    """keep runs with this preset"""
    velocity_cap: Optional[float] = None
    """keep runs with this cap"""
    any_cap: bool = False
    """keep runs with any cap, each cap its own row"""


Cli = Union[
    Annotated[Beta, tyro.conf.subcommand("beta")],
    Annotated[NoVelocity, tyro.conf.subcommand("no-velocity")],
    Annotated[Cap, tyro.conf.subcommand("cap")],
    Annotated[Completeness, tyro.conf.subcommand("completeness")],
    Annotated[Report, tyro.conf.subcommand("report")],
    Annotated[Collect, tyro.conf.subcommand("collect")],
]


class SweepError(ValueError):
    """Bad input or an unreachable cluster: one line, exit status 2, nothing run or written."""


# ----------------------------------------------------------------------------------------------------------------
# Grid table. One row per experiment: its figure, its default tasks (None: every task of ppo_stabilize.TASKS), its
# beta grid and its conditions ("variants": the ppo_stabilize.py flags that distinguish the curves of one figure).
#
# The beta grid spans zero, small, moderate and dominant penalties. On the planar tasks r0 lies in [-11, 1] (double
# cart [-10, 2]) per step, and e_v is about 10-100 during a swing-up (bounded by the joint-speed clamp at 500-900,
# docs/tasks.md), so beta = 0.01 is a small correction, 0.1 comparable to r0, 1 and 10 dominant (Table 2: pendubot and
# franka already fail at beta = 1 raw). One grid for every task, so the figures share an x axis. Fig. 6's grid adds
# the paper's 1e-3, which repairs Franka Partial, and stops at 1.
# At beta = 0 the capped reward is the raw one (r0 - 0 * min(e_v, c) = r0), so `cap` trains beta = 0 once (raw) and
# the report draws both curves from it (same_at_beta0).
# ----------------------------------------------------------------------------------------------------------------
BETAS = (0.0, 0.01, 0.1, 1.0, 10.0)
COMPLETENESS_BETAS = (0.0, 1e-3, 0.01, 0.1, 1.0)
VELOCITY_CAP = 4.0  # eq. 3 (eq:main_velocity_cap): c = 4


@dataclass(frozen=True)
class Experiment:
    figure: str
    tasks: Optional[Tuple[str, ...]]  # None: every task in ppo_stabilize.TASKS
    betas: Tuple[float, ...]
    variants: Tuple[Tuple[str, Dict[str, object]], ...]  # (label, ppo_stabilize.Args fields); None = the default
    same_at_beta0: Tuple[str, ...] = ()  # variants whose beta = 0 point is the first variant's run


GRIDS: Dict[str, Experiment] = {
    "beta": Experiment("Fig. 2", None, BETAS, (("full", {"obs": "full"}),)),
    "no-velocity": Experiment(
        "Fig. 3", None, (0.0,), (("full", {"obs": "full"}), ("no-velocity", {"obs": "no-velocity"}))
    ),
    "cap": Experiment(
        "Fig. 4",
        ("pendubot", "franka"),
        BETAS,
        (("raw", {"obs": "full", "velocity_cap": None}), ("capped", {"obs": "full", "velocity_cap": VELOCITY_CAP})),
        same_at_beta0=("capped",),
    ),
    "completeness": Experiment(
        "Fig. 6",
        ("franka",),
        COMPLETENESS_BETAS,
        (("Full", {"obs": "full", "franka_target": "full"}), ("Partial", {"obs": "full", "franka_target": "partial"})),
    ),
}
assert tuple(GRIDS) == get_args(ExperimentName)
FIGURE_FILES = {
    "beta": "fig2_beta",
    "no-velocity": "fig3_no_velocity",
    "cap": "fig4_cap",
    "completeness": "fig6_completeness",
}
EXPERIMENT_OF = {Beta: "beta", NoVelocity: "no-velocity", Cap: "cap", Completeness: "completeness"}


# ----------------------------------------------------------------------------------------------------------------
# Grid expansion and checks: everything is validated (tasks, flags, every point's resolved config) before any run.
# ----------------------------------------------------------------------------------------------------------------
@dataclass
class Point:
    experiment: str
    task: str
    variant: str
    beta: float
    seed: int
    argv: List[str]  # ppo_stabilize.py flags that define the run (its config)
    cfg: dict  # ppo_stabilize.resolve_config of exactly those flags
    name: str  # ppo_stabilize.default_run_name(cfg): the run folder and the record folder

    def label(self) -> str:
        return f"{self.task} {self.variant} beta={self.beta:g} seed={self.seed}"


def flag(field: str) -> str:
    return "--" + field.replace("_", "-")


def grid_tasks(experiment: str, args: GridArgs) -> List[str]:
    """--tasks (tyro has checked each against ppo_stabilize.TaskName) or the grid's, in order, each once."""
    if args.tasks is not None:
        tasks = list(dict.fromkeys(args.tasks))
        unknown = [t for t in tasks if t not in ppo_stabilize.TASKS]  # Args built in Python skip tyro's check
        if unknown:
            raise SweepError(
                f"{experiment}: unknown task {unknown[0]!r}; choose one of: {', '.join(ppo_stabilize.TASKS)}"
            )
        return tasks
    return list(ppo_stabilize.TASKS if GRIDS[experiment].tasks is None else GRIDS[experiment].tasks)


def check_grid_args(args: GridArgs):
    if args.backend not in BACKENDS:
        raise SweepError(f"unknown --backend {args.backend!r}; choose one of: {', '.join(BACKENDS)}")
    if args.address is not None and args.backend != "ray":
        raise SweepError("--address is only used with --backend ray")
    if args.preset not in ppo_stabilize.PRESETS:
        raise SweepError(f"unknown --preset {args.preset!r}; choose one of: {', '.join(ppo_stabilize.PRESETS)}")
    if not args.seeds or len(set(args.seeds)) != len(args.seeds):
        raise SweepError(f"--seeds needs one or more distinct seeds, got {' '.join(map(str, args.seeds))}")
    if args.betas is not None and (not args.betas or len(set(args.betas)) != len(args.betas)):
        raise SweepError("--betas needs one or more distinct values")
    for name in ("threads_per_run", "jobs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise SweepError(f"{flag(name)} must be >= 1, got {value}")
    if args.retries < 0 or args.gpus_per_run < 0:
        raise SweepError(f"--retries and --gpus-per-run must be >= 0, got {args.retries}, {args.gpus_per_run}")
    if not os.path.isfile(os.path.join(ROOT, args.script)):
        raise SweepError(f"--script {args.script}: no such file")
    # the driver writes the records; the runs folder is written here only by the local backend (Ray: on the nodes)
    for name in ("results_dir",) + (("runs_dir",) if args.backend == "local" else ()):
        problem = ppo_stabilize.output_dir_problem(os.path.join(ROOT, getattr(args, name)))
        if problem:
            raise SweepError(
                f"{flag(name)} {getattr(args, name)}: {problem}; give a writable directory, or one that can be created"
            )
    try:
        device = ppo_stabilize.torch.device(args.device)
    except RuntimeError:
        raise SweepError(f"--device {args.device!r} is not a torch device (e.g. cpu, cuda, cuda:0)") from None
    if device.type == "cuda" and args.backend == "local" and not ppo_stabilize.torch.cuda.is_available():
        raise SweepError(f"--device {args.device}: CUDA is not available on this machine")


def expand_grid(experiment: str, args: GridArgs) -> List[Point]:
    """The grid's points, seed-major (every point of seed 0, then of seed 1, ...), so a grid stopped early has whole
    figures with fewer seeds. Raises SweepError before anything runs."""
    grid = GRIDS[experiment]
    check_grid_args(args)
    tasks = grid_tasks(experiment, args)
    fields = {f.name for f in dataclasses.fields(ppo_stabilize.Args)}
    for label, flags in grid.variants:
        for field in flags:
            if field not in fields:
                raise SweepError(
                    f"{experiment}: ppo_stabilize.py has no {flag(field)} flag yet (needed by the {label!r} condition)"
                )
    budget = []
    for field in ("iterations", "num_envs", "num_steps", "checkpoint_interval", "eval_bank_size"):
        if getattr(args, field) is not None:
            budget += [flag(field), str(getattr(args, field))]
    betas = tuple(float(b) for b in (args.betas if args.betas is not None else grid.betas))
    points = []
    for seed in args.seeds:
        for task in tasks:
            for label, flags in grid.variants:
                for beta in betas:
                    if beta == 0.0 and label in grid.same_at_beta0:
                        continue  # the first variant's beta = 0 run is this point too
                    argv = ["--task", task, "--beta", repr(beta), "--seed", str(seed), "--preset", args.preset]
                    for field, value in flags.items():
                        if value is not None:
                            argv += [flag(field), str(value)]
                    argv += budget
                    try:
                        cfg = ppo_stabilize.resolve_config(tyro.cli(ppo_stabilize.Args, args=argv))
                    except ppo_stabilize.ConfigError as exc:
                        raise SweepError(f"{experiment}: {task} {label} beta={beta:g} seed={seed}: {exc}") from None
                    points.append(
                        Point(experiment, task, label, beta, seed, argv, cfg, ppo_stabilize.default_run_name(cfg))
                    )
    return points


def runtime_flags(args: GridArgs) -> List[str]:
    k = str(args.threads_per_run)
    return [
        "--runs-dir",
        args.runs_dir,
        "--sim-threads",
        k,
        "--torch-threads",
        k,
        "--no-progress",
        "--device",
        args.device,
    ]


# ----------------------------------------------------------------------------------------------------------------
# One run. The same function runs in a thread of the local pool and as a Ray task on a cluster node: it starts the
# training script as a child process, logs its output next to its run folder (<runs-dir>/<name>.log, appended per
# attempt), and returns the run's small record files as text, so the driver writes the records (no shared
# filesystem needed). Only the standard library is used here: a Ray worker needs nothing of this file's imports.
# ----------------------------------------------------------------------------------------------------------------
RECORD_SOURCES = ("summary.json", "config.json", "metrics.csv", "eval.jsonl")


def read_run_files(run_dir: str) -> Dict[str, str]:
    files = {}
    for name in RECORD_SOURCES:
        path = os.path.join(run_dir, name)
        if os.path.exists(path):
            with open(path) as f:
                files[name] = f.read()
    return files


def log_tail(path: str, lines: int = 15) -> str:
    try:
        with open(path, errors="replace") as f:
            return "".join(f.readlines()[-lines:]).strip()
    except OSError:
        return ""


def stop_child(proc: subprocess.Popen, grace_s: float = 30.0):
    """SIGINT (what Ctrl-C gives a single run: its checkpoints are written atomically), then SIGKILL."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGKILL, 10.0)):
        if proc.poll() is not None:
            return
        try:
            os.killpg(proc.pid, sig)  # the child leads its own process group (start_new_session)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            pass


# Started as `python -c UNBLOCK_SIGINT script flags...`, which becomes `python script flags...` (same process, exec):
# a Ray worker blocks SIGINT and a blocked signal stays blocked across exec, which would make the run deaf to the
# stop request (stop_child).
UNBLOCK_SIGINT = (
    "import os, signal, sys; signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
    "signal.signal(signal.SIGINT, signal.SIG_DFL); "
    "os.execv(sys.executable, [sys.executable] + sys.argv[1:])"
)


def execute_run(job: dict, guard=None) -> dict:
    """Run one grid point to the end. `job`: name, script, argv, workdir, runs_dir, threads, attempt.
    `guard` (local backend only) tracks the child so Ctrl-C can stop it; a Ray task is stopped by ray.cancel,
    which raises KeyboardInterrupt here."""
    start = time.time()
    runs_dir = os.path.join(job["workdir"], job["runs_dir"])
    os.makedirs(runs_dir, exist_ok=True)
    log_path = os.path.join(runs_dir, job["name"] + ".log")
    k = str(job["threads"])
    env = dict(os.environ, OMP_NUM_THREADS=k, MKL_NUM_THREADS=k, OPENBLAS_NUM_THREADS=k)
    cmd = [sys.executable, job["script"], *job["argv"]]
    result = dict(name=job["name"], attempt=job["attempt"], host=socket.gethostname(), log=log_path)
    if guard is not None and not guard.may_start():
        return dict(result, ok=False, interrupted=True, returncode=None, error="not started (interrupted)")
    with open(log_path, "a") as log:
        log.write(
            f"=== sweep attempt {job['attempt']}, {time.strftime('%Y-%m-%d %H:%M:%S')} on "
            f"{result['host']}: {shlex.join(cmd)}\n"
        )
        log.flush()
        proc = subprocess.Popen(
            [sys.executable, "-c", UNBLOCK_SIGINT, *cmd[1:]],
            cwd=job["workdir"],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        if guard is not None and not guard.add(proc):
            stop_child(proc)
        try:
            while True:  # short waits: ray.cancel's KeyboardInterrupt only arrives between Python bytecodes
                try:
                    returncode = proc.wait(timeout=0.5)
                    break
                except subprocess.TimeoutExpired:
                    pass
        except BaseException:  # Ctrl-C / ray.cancel: stop the run (it resumes from its checkpoint next time)
            stop_child(proc)
            raise
        finally:
            if guard is not None:
                guard.discard(proc)
    result.update(returncode=returncode, wall_s=time.time() - start, interrupted=False)
    files = read_run_files(os.path.join(runs_dir, job["name"])) if returncode == 0 else {}
    if returncode == 0 and "summary.json" in files and "config.json" in files:
        return dict(result, ok=True, files=files)
    error = log_tail(log_path) if returncode != 0 else "exited 0 but left no summary.json/config.json"
    return dict(result, ok=False, error=error)


# ----------------------------------------------------------------------------------------------------------------
# Backends: submit(job) -> handle, wait(handles, timeout) -> [(handle, result)], stop(handles) -> [(handle, result)]
# of runs that still finished. Failures inside a backend come back as results with ok=False, never as exceptions.
# ----------------------------------------------------------------------------------------------------------------
def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


class LocalBackend:
    """A thread pool of `jobs` workers, each waiting on one child process (the children do the work)."""

    def __init__(self, args: GridArgs):
        self.capacity = args.jobs or max(1, cpu_count() // args.threads_per_run)
        self.pool = concurrent.futures.ThreadPoolExecutor(max_workers=self.capacity)
        self.lock, self.children, self.stopping = threading.Lock(), set(), False

    def describe(self) -> str:
        return f"local, {self.capacity} run(s) at a time"

    # guard used by execute_run
    def may_start(self) -> bool:
        return not self.stopping

    def add(self, proc) -> bool:
        with self.lock:
            self.children.add(proc)
            return not self.stopping

    def discard(self, proc):
        with self.lock:
            self.children.discard(proc)

    def submit(self, job: dict):
        return self.pool.submit(execute_run, job, self)

    @staticmethod
    def _result(future) -> dict:
        try:
            return future.result()
        except Exception as exc:  # a bug or an OS error around the child: counts as a failed attempt
            return dict(ok=False, interrupted=False, returncode=None, error=f"{type(exc).__name__}: {exc}")

    def wait(self, handles, timeout: float):
        done, _ = concurrent.futures.wait(handles, timeout=timeout, return_when=concurrent.futures.FIRST_COMPLETED)
        return [(f, self._result(f)) for f in done]

    def stop(self, handles):
        with self.lock:
            self.stopping = True
            children = list(self.children)
        stoppers = [threading.Thread(target=stop_child, args=(p,)) for p in children]
        for t in stoppers:
            t.start()
        for t in stoppers:
            t.join()
        self.pool.shutdown(wait=True, cancel_futures=True)
        return [(f, self._result(f)) for f in handles if f.done() and not f.cancelled()]

    def close(self):
        self.pool.shutdown(wait=True)


def resolve_ray_address(address: str) -> str:
    """host:port to join, checked with a plain TCP connect: a clear error for an unreachable head instead of Ray's
    own connection retries (minutes of log lines). 'auto' is $RAY_ADDRESS or the cluster `ray start` left here."""
    if address == "auto":
        recorded = os.path.join(os.environ.get("RAY_TMPDIR", "/tmp/ray"), "ray_current_cluster")
        address = os.environ.get("RAY_ADDRESS") or (read_text(recorded).strip() if os.path.exists(recorded) else "")
        if not address:
            raise SweepError("--address auto: no Ray cluster was started on this machine (ray start --head)")
    hostport = address[len("ray://") :] if address.startswith("ray://") else address
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise SweepError(f"--address {address!r}: expected host:port, ray://host:port or auto")
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as exc:
        raise SweepError(f"--address {address}: no Ray cluster reachable ({exc.strerror or exc})") from None
    return address


class RayBackend:
    """Each run is a Ray task asking for --threads-per-run CPUs and --gpus-per-run GPUs; the task runs execute_run
    on whichever node Ray picks. Assumes every node has this project at the same path (shared filesystem or the
    same image) with the same Python environment; run folders and logs stay on the node that ran them, records
    come back to the driver."""

    def __init__(self, args: GridArgs):
        try:
            import ray
        except ImportError:
            raise SweepError("--backend ray needs the ray package (pip install -r requirements.txt)") from None
        import logging

        address = resolve_ray_address(args.address) if args.address is not None else None
        try:
            if address is None:  # "local": a new instance even when $RAY_ADDRESS is set
                ray.init(
                    address="local",
                    num_cpus=cpu_count(),
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=logging.WARNING,
                )
            else:
                ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
        except Exception as exc:
            first = (str(exc).strip().splitlines() or [""])[0]
            raise SweepError(
                f"--address {args.address}: cannot join the Ray cluster ({type(exc).__name__}: {first})"
            ) from None
        if __name__ != "__main__":  # imported (tests, notebooks): ship this module's functions by value
            ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        self.ray = ray
        self.capacity = args.jobs or 10**9
        self.task = ray.remote(num_cpus=args.threads_per_run, num_gpus=args.gpus_per_run, max_retries=0)(execute_run)
        resources = ray.cluster_resources()
        self.where = (
            f"ray at {address or 'a private local instance'}, {resources.get('CPU', 0):g} CPUs, "
            f"{resources.get('GPU', 0):g} GPUs"
        )

    def describe(self) -> str:
        return self.where

    def submit(self, job: dict):
        return self.task.remote(job)

    def _result(self, ref) -> dict:
        try:
            return self.ray.get(ref)
        except Exception as exc:  # task error, worker or node lost, cancelled
            first = (str(exc).strip().splitlines() or [""])[0]
            return dict(ok=False, interrupted=False, returncode=None, error=f"{type(exc).__name__}: {first}")

    def wait(self, handles, timeout: float):
        ready, _ = self.ray.wait(handles, num_returns=1, timeout=timeout)
        return [(r, self._result(r)) for r in ready]

    def stop(self, handles):
        for ref in handles:
            self.ray.cancel(ref)  # KeyboardInterrupt inside the task: it stops its child, then ends
        ready, _ = self.ray.wait(handles, num_returns=len(handles), timeout=60.0) if handles else ([], [])
        results = [(r, self._result(r)) for r in ready]
        self.ray.shutdown()
        return results

    def close(self):
        self.ray.shutdown()


def make_backend(args: GridArgs):
    return RayBackend(args) if args.backend == "ray" else LocalBackend(args)


# ----------------------------------------------------------------------------------------------------------------
# Records: results/<experiment>/<run name>/ = summary.json and config.json (as ppo_stabilize.py wrote them) and
# curves.csv (per iteration: training metrics of metrics.csv joined with the evaluations of eval.jsonl as eval_*).
# Written into a temporary folder and renamed, so a record is whole or absent.
# ----------------------------------------------------------------------------------------------------------------
CURVE_FIELDS = (
    "iteration",
    "env_steps",
    "wall_s",
    "mean_return",
    "value_loss",
    "mean_episode_r0",
    "mean_r0",
    "mean_e_v",
    "kl",
    "action_std",
    "diverged_total",
)
EVAL_SKIP = ("iteration", "env_steps", "wall_s")


def compact(value) -> str:
    """A CSV cell with at most 6 significant digits (keeps records small)."""
    if value is None or value == "":
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int):
        return str(value)
    try:
        number = float(value)
    except ValueError:
        return str(value)
    if number.is_integer() and abs(number) < 1e15 and "." not in str(value) and "e" not in str(value).lower():
        return str(int(number))
    return f"{number:.6g}"


def curves_csv(metrics_text: str, eval_text: str) -> str:
    rows = list(csv.DictReader(metrics_text.splitlines()))
    evals = {}
    for line in eval_text.splitlines():
        if line.strip():
            e = json.loads(line)
            evals[int(e["iteration"])] = e
    eval_keys = []
    for e in evals.values():
        eval_keys += [k for k in e if k not in EVAL_SKIP and k not in eval_keys]
    fields = [f for f in CURVE_FIELDS if rows and f in rows[0]]
    lines = [",".join(fields + [f"eval_{k}" for k in eval_keys])]
    for row in rows:
        e = evals.get(int(row["iteration"]), {})
        lines.append(",".join([compact(row[f]) for f in fields] + [compact(e.get(k)) for k in eval_keys]))
    return "\n".join(lines) + "\n"


def shown(path: str) -> str:
    """A path as printed: relative to this project's folder when inside it."""
    rel = os.path.relpath(path, ROOT)
    return path if rel.startswith("..") else rel


def record_dir(args_results_dir: str, experiment: str, name: str) -> str:
    return os.path.join(ROOT, args_results_dir, experiment, name)


def read_text(path: str) -> str:
    with open(path) as f:
        return f.read()


def read_json(path: str) -> Optional[dict]:
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def finished_files(point: Point, args: GridArgs) -> Tuple[Optional[str], Optional[Dict[str, str]]]:
    """Is this point finished? ('recorded', None): its record is here; ('runs', files): its run folder holds a
    summary with the same config (e.g. run before, by hand or by another grid); ('records', files): another
    experiment's record of the same run; (None, None): it has to run."""
    own = record_dir(args.results_dir, point.experiment, point.name)
    if read_json(os.path.join(own, "config.json")) == point.cfg and os.path.exists(os.path.join(own, "summary.json")):
        return "recorded", None
    run_dir = os.path.join(ROOT, args.runs_dir, point.name)
    if read_json(os.path.join(run_dir, "config.json")) == point.cfg and os.path.exists(
        os.path.join(run_dir, "summary.json")
    ):
        return "runs", read_run_files(run_dir)
    for other in GRIDS:
        path = record_dir(args.results_dir, other, point.name)
        if (
            other != point.experiment
            and read_json(os.path.join(path, "config.json")) == point.cfg
            and os.path.exists(os.path.join(path, "curves.csv"))
        ):
            return "records", {
                n: read_text(os.path.join(path, n)) for n in ("summary.json", "config.json", "curves.csv")
            }
    return None, None


def write_record(point: Point, args: GridArgs, files: Dict[str, str]):
    """Atomically write results/<experiment>/<name>/ from a finished run's files."""
    if json.loads(files["config.json"]) != point.cfg:
        raise ValueError(f"{point.name}: the run's config.json differs from the grid point's config")
    final = record_dir(args.results_dir, point.experiment, point.name)
    tmp = f"{final}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    curves = files.get("curves.csv") or curves_csv(files.get("metrics.csv", ""), files.get("eval.jsonl", ""))
    for name, text in (
        ("summary.json", files["summary.json"]),
        ("config.json", files["config.json"]),
        ("curves.csv", curves),
    ):
        with open(os.path.join(tmp, name), "w") as f:
            f.write(text)
    if os.path.exists(final):  # an incomplete record (e.g. written by hand): replace it
        shutil.rmtree(final)
    os.replace(tmp, final)


def record_failure(point: Point, args: GridArgs, result: dict):
    """One line per failed attempt in results/<experiment>/failures.jsonl: which run, why, where its log is."""
    os.makedirs(os.path.join(ROOT, args.results_dir, point.experiment), exist_ok=True)
    line = dict(
        time=time.strftime("%Y-%m-%d %H:%M:%S"),
        run=point.name,
        task=point.task,
        variant=point.variant,
        beta=point.beta,
        seed=point.seed,
        attempt=result.get("attempt"),
        returncode=result.get("returncode"),
        host=result.get("host"),
        log=shown(result["log"]) if result.get("log") else None,
        error=result.get("error", ""),
    )
    with open(os.path.join(ROOT, args.results_dir, point.experiment, "failures.jsonl"), "a") as f:
        f.write(json.dumps(line) + "\n")


# ----------------------------------------------------------------------------------------------------------------
# The grid loop: skip finished points, run the others `capacity` at a time, retry a failed run up to --retries
# times (after the runs already queued), stop cleanly on Ctrl-C / SIGTERM keeping every finished record.
# ----------------------------------------------------------------------------------------------------------------
def run_grid(experiment: str, args: GridArgs) -> int:
    points = expand_grid(experiment, args)
    grid = GRIDS[experiment]
    status = {p.name: finished_files(p, args) for p in points}
    todo = [p for p in points if status[p.name][0] is None]
    from_earlier = [p for p in points if status[p.name][0] in ("runs", "records")]
    values = lambda xs: " ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in dict.fromkeys(xs))  # noqa
    print(
        f"{experiment} ({grid.figure}): {len(points)} runs (tasks {values(p.task for p in points)}; conditions "
        f"{values(p.variant for p in points)}; beta {values(p.beta for p in points)}; seeds "
        f"{values(p.seed for p in points)}): {len(points) - len(todo)} finished, {len(todo)} to run"
        + (
            f" ({len(from_earlier)} finished in {args.runs_dir}/ or in another experiment's records: "
            f"{'to record' if args.dry_run else 'recorded now'})"
            if from_earlier
            else ""
        )
    )
    if args.dry_run:
        for p in points:
            print(f"  {'to run  ' if status[p.name][0] is None else 'finished'} {p.label():45s} {p.name}")
        for p in todo:
            print("  " + shlex.join(["python", args.script, *p.argv, *runtime_flags(args)]))
        return 0
    backend = make_backend(args) if todo else None  # Ray: joins the cluster (or fails, one line) before any write
    for p in from_earlier:
        write_record(p, args, status[p.name][1])
    if not todo:
        print(f"nothing to run; records in {os.path.join(args.results_dir, experiment)}/")
        return 0
    print(
        f"backend: {backend.describe()}; {args.threads_per_run} thread(s) per run; logs: "
        f"{os.path.join(args.runs_dir, '<run>.log')}"
    )
    jobs = {
        p.name: dict(
            name=p.name,
            script=args.script,
            argv=p.argv + runtime_flags(args),
            workdir=ROOT,
            runs_dir=args.runs_dir,
            threads=args.threads_per_run,
        )
        for p in todo
    }
    pending, in_flight, attempts = deque(todo), {}, {}
    done, failed = 0, []
    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(points), initial=len(points) - len(todo), desc=experiment, unit="run", dynamic_ncols=True)

    def say(text: str):
        (bar.write if bar is not None else print)(text)

    def finish(point: Point, result: dict) -> bool:
        nonlocal done
        if result.get("ok"):
            try:
                write_record(point, args, result["files"])
                done += 1
                return True
            except (ValueError, KeyError, OSError) as exc:
                result = dict(result, ok=False, error=f"record not written: {exc}")
        if result.get("interrupted"):
            return False
        record_failure(point, args, result)
        retry = attempts[point.name] <= args.retries
        say(
            f"failed: {point.label()} (attempt {attempts[point.name]}/{args.retries + 1}, exit "
            f"{result.get('returncode')}); {'retrying later' if retry else 'giving up'}; log: "
            f"{result.get('log') or '-'}"
        )
        if retry:
            pending.append(point)
        else:
            failed.append(point)
        return not retry

    def show():
        if bar is not None:
            bar.set_postfix_str(
                f"done {len(points) - len(todo) + done}, failed {len(failed)}, remaining "
                f"{len(pending) + len(in_flight)} ({len(in_flight)} running)"
            )

    def on_sigterm(signum, frame):  # SIGTERM / SIGHUP: stop as on Ctrl-C
        raise KeyboardInterrupt

    main_thread = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, on_sigterm) for sig in (signal.SIGTERM, signal.SIGHUP)} if main_thread else {}
    interrupted = False
    try:
        while pending or in_flight:
            while pending and len(in_flight) < backend.capacity:
                point = pending.popleft()
                attempts[point.name] = attempts.get(point.name, 0) + 1
                in_flight[backend.submit(dict(jobs[point.name], attempt=attempts[point.name]))] = point
            show()
            for handle, result in backend.wait(list(in_flight), timeout=1.0):
                if finish(in_flight.pop(handle), result) and bar is not None:
                    bar.update(1)
        show()
        backend.close()
    except KeyboardInterrupt:
        interrupted = True
        say("interrupted: stopping the running runs (they resume from their last checkpoint next time)...")
        for handle, result in backend.stop(list(in_flight)):
            if result.get("ok"):
                finish(in_flight.pop(handle), result)
    except BaseException:  # a bug here: stop the runs rather than leave them running unwatched
        backend.stop(list(in_flight))
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if bar is not None:
            bar.close()
    where = os.path.join(args.results_dir, experiment)
    print(
        f"{experiment}: {done} run(s) finished in this sitting"
        + (f", {len(failed)} failed {args.retries + 1} time(s)" if failed else "")
        + f"; {len(points) - len(todo) + done}/{len(points)} recorded in {where}/"
    )
    for p in failed:
        print(f"  failed: {p.label()}: see {where}/failures.jsonl and {os.path.join(args.runs_dir, p.name)}.log")
    if interrupted:
        print("run the same command again to continue the grid")
        return 130
    if failed:
        return 1
    print(f"next: python sweep.py report {experiment}")
    return 0


# ----------------------------------------------------------------------------------------------------------------
# Report: Figs. 2, 3, 4, 6 (best evaluation per seed, mean +- population std over seeds, as the paper's bands) and
# App. C (training return, eq. appendix_mean_return, and value loss, eq. appendix_value_loss, per iteration).
# ----------------------------------------------------------------------------------------------------------------
# Numbers the paper states in its text (success, dwell s), to print beside ours; None where the text gives none.
PAPER_TEXT = {
    ("beta", "full", 0.0): {
        "acrobot": (1.00, 8.13),
        "pendubot": (0.973, 7.00),
        "cartpole": (1.00, 7.81),
        "double_cartpole": (1.00, 8.88),
        "quadcopter": (0.894, 10.09),
        "franka": (0.870, 14.86),
        "humanoid": (0.997, 6.74),
    },
    ("no-velocity", "no-velocity", 0.0): {
        "pendubot": (0.009, 2.34e-4),
        "quadcopter": (0.0, 0.0),
        "double_cartpole": (0.995, 0.0166),
        "cartpole": (0.755, 0.63),
        "franka": (None, 11.54),
        "humanoid": (None, 5.28),
    },
}
for key in (("no-velocity", "full", 0.0), ("cap", "raw", 0.0), ("cap", "capped", 0.0)):  # the same beta = 0 runs
    PAPER_TEXT[key] = PAPER_TEXT[("beta", "full", 0.0)]
PAPER_TEXT[("completeness", "Full", 0.0)] = {"franka": PAPER_TEXT[("beta", "full", 0.0)]["franka"]}  # Table 1 reward
PAPER_TEXT[("completeness", "Partial", 1e-3)] = {"franka": (None, 15.13)}
# Fig. 6 text: Partial at beta = 0 has P_v = 0.088 +- 0.030 (Full 0.759 +- 0.016); beta = 1e-3 repairs Partial to
# 15.13 +- 1.31 s dwell and P_v = 0.775 +- 0.071. Table 2 (seed 42 only): pendubot dwell 6.87 s (beta 0), 0.018 s
# (beta 1 raw), 5.72 s (beta 1 capped); franka 14.58, 0.008, 9.46 s.
PAPER_NOTES = {
    "cap": "paper, Table 2 (seed 42 only, best dwell): pendubot 6.87 s at beta 0, 0.018 s at beta 1 raw, 5.72 s at "
    "beta 1 capped; franka 14.58, 0.008, 9.46 s",
    "completeness": "paper, Fig. 6 text: Partial at beta 0 P_v = 0.088 +- 0.030 vs Full 0.759 +- 0.016; beta 1e-3 "
    "repairs Partial to 15.13 +- 1.31 s dwell, P_v = 0.775 +- 0.071",
}
# Fig. 6 occupancies, evaluation keys of the Franka task (its success_parts): P_pR = E_{i,t}[C_p C_R] and
# P_v = E_{i,t}[C_v] (missing keys give empty cells and empty panels).
OCCUPANCY_KEYS = ("P_pR", "P_v")


def moving_average(x, window: int = 51) -> np.ndarray:
    """App. C: centred moving average over `window` (odd) iterations. Each value averages the iterations within
    +-window//2 that exist, so the window shrinks one-sidedly at the ends (value 0 averages x[0..window//2]).
    Non-finite entries (iterations in which no episode finished) are left out; an all-missing window gives NaN."""
    x = np.asarray(x, dtype=float)
    half, out = window // 2, np.full(len(x), np.nan)
    for i in range(len(x)):
        w = x[max(0, i - half) : i + half + 1]
        w = w[np.isfinite(w)]
        if len(w):
            out[i] = w.mean()
    return out


def mean_std(values) -> Tuple[float, float]:
    """Mean and population std (ddof = 0) over seeds, the paper's bands; NaNs are left out."""
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if not len(a):
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std(ddof=0))


def seed_mean_std(curves: List[np.ndarray]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Across-seed mean, population std and seed count per iteration of curves of possibly different lengths."""
    n = max(len(c) for c in curves)
    a = np.full((len(curves), n), np.nan)
    for i, c in enumerate(curves):
        a[i, : len(c)] = c
    count = np.isfinite(a).sum(axis=0)
    safe = np.where(np.isfinite(a), a, 0.0)
    mean = np.where(count > 0, safe.sum(axis=0) / np.maximum(count, 1), np.nan)
    var = np.where(
        count > 0, (np.where(np.isfinite(a), (a - mean) ** 2, 0.0)).sum(axis=0) / np.maximum(count, 1), np.nan
    )
    return mean, np.sqrt(var), count


def variant_of(experiment: str, cfg: dict) -> Optional[str]:
    for label, flags in GRIDS[experiment].variants:
        if all(cfg.get(k) == v for k, v in flags.items()):
            return label
    return None


def evaluations_from_curves(path: str) -> List[dict]:
    """A record's evaluations in iteration order, from the eval_* columns of its curves.csv (the rows that have
    one), as ppo_stabilize.run_statistics reads them."""
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("eval_dwell")]
    return [
        dict(
            iteration=int(r["iteration"]),
            env_steps=int(float(r["env_steps"])),
            **{k[5:]: float(v) for k, v in r.items() if k.startswith("eval_") and v != ""},
        )
        for r in rows
    ]


def record_statistics(summary: dict, curves: str) -> dict:
    """The reported statistics of one record (docs/ppo_stabilize.md, Reported statistics): paper-cadence best,
    final, last-10 median and best of all from its evaluations, and best.pt on the test bank where recorded."""
    stats = ppo_stabilize.run_statistics(evaluations_from_curves(curves))
    stats.update(test=summary.get("best_test"), final_test=summary.get("final_test"))
    return stats


def load_records(experiment: str, args: Report) -> List[dict]:
    folder = os.path.join(ROOT, args.results_dir, experiment)
    if not os.path.isdir(folder):
        raise SweepError(
            f"no records in {os.path.join(args.results_dir, experiment)}/; run `python sweep.py {experiment}` first"
        )
    records, seen = [], {}
    for name in sorted(os.listdir(folder)):
        if ".tmp" in name:  # a record being written (or left by a killed driver)
            continue
        cfg = read_json(os.path.join(folder, name, "config.json"))
        summary = read_json(os.path.join(folder, name, "summary.json"))
        if cfg is None or summary is None or not os.path.exists(os.path.join(folder, name, "curves.csv")):
            continue
        if (
            (args.iterations is not None and cfg["iterations"] != args.iterations)
            or (args.preset is not None and cfg["preset"] != args.preset)
            or (args.seeds is not None and cfg["seed"] not in args.seeds)
        ):
            continue
        variant = variant_of(experiment, cfg)
        if variant is None:
            continue
        rec = dict(
            name=name,
            cfg=cfg,
            summary=summary,
            variant=variant,
            task=cfg["task"],
            beta=cfg["beta"],
            seed=cfg["seed"],
            curves=os.path.join(folder, name, "curves.csv"),
        )
        rec["stats"] = record_statistics(summary, rec["curves"])
        key = (rec["task"], variant, rec["beta"], rec["seed"])
        if key in seen:
            raise SweepError(
                f"{experiment}: two records for {rec['task']} {variant} beta={rec['beta']:g} seed="
                f"{rec['seed']} ({seen[key]}, {name}); choose one budget with --iterations/--preset"
            )
        seen[key] = name
        records.append(rec)
        for other in GRIDS[experiment].same_at_beta0:  # beta = 0: the capped reward is the raw one
            if rec["beta"] == 0.0 and variant == GRIDS[experiment].variants[0][0]:
                records.append(dict(rec, variant=other))
    if not records:
        raise SweepError(
            f"no complete records in {os.path.join(args.results_dir, experiment)}/ (with the filters given)"
        )
    return records


# row key prefix -> the statistic of record_statistics; "cadence" (paper-cadence best) is the headline
STATISTICS = (
    ("cadence", "paper_cadence_best"),
    ("last10", "last10_median"),
    ("final", "final"),
    ("best", "best_all"),
    ("test", "test"),
)


def aggregate(experiment: str, records: List[dict]) -> List[dict]:
    """One row per (task, variant, beta): each statistic of STATISTICS, mean +- population std over seeds (NaN
    where a seed has none, e.g. no test-bank figure in a record made before the test bank)."""
    groups = {}
    for r in records:
        groups.setdefault((r["task"], r["variant"], r["beta"]), []).append(r)
    rows = []
    for (task, variant, beta), rs in groups.items():
        rs = sorted(rs, key=lambda r: r["seed"])
        row = dict(
            task=task,
            variant=variant,
            beta=beta,
            n_seeds=len(rs),
            seeds=" ".join(str(r["seed"]) for r in rs),
            iterations=" ".join(sorted({str(r["cfg"]["iterations"]) for r in rs})),
            env_steps=" ".join(sorted({str(r["summary"]["env_steps"]) for r in rs})),
            wall_min=mean_std([r["summary"]["wall_s"] / 60 for r in rs])[0],
        )
        for which, statistic in STATISTICS:
            for key, short in (
                ("dwell", "dwell"),
                ("success_rate", "success"),
                *((k, k) for k in (OCCUPANCY_KEYS if experiment == "completeness" else ())),
            ):
                vals = [(r["stats"][statistic] or {}).get(key, float("nan")) for r in rs]
                row[f"{which}_{short}_mean"], row[f"{which}_{short}_std"] = mean_std(vals)
                row[f"{which}_{short}_per_seed"] = vals  # in the order of "seeds"
        rows.append(row)
    order, variants = list(ppo_stabilize.TASKS), [label for label, _ in GRIDS[experiment].variants]
    rows.sort(
        key=lambda r: (
            order.index(r["task"]) if r["task"] in order else len(order),
            r["task"],
            variants.index(r["variant"]),
            r["beta"],
        )
    )
    return rows


def cell(value) -> str:
    """A CSV cell: floats compact, per-seed lists space-separated in the row's seed order."""
    if isinstance(value, list):
        return " ".join(cell(v) for v in value)
    return compact(value) if isinstance(value, float) else value


def write_csv(path: str, rows: List[dict]):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        for row in rows:
            w.writerow({k: cell(v) for k, v in row.items()})


def fmt(mean: float, std: float, digits: int = 2) -> str:
    return "-" if not math.isfinite(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def markdown_table(experiment: str, rows: List[dict]) -> str:
    occ = experiment == "completeness"
    head = (
        [
            "task",
            "condition",
            "β",
            "seeds",
            "iterations",
            "env steps / run",
            "min / run",
            "dwell (s), paper-cadence best",
            "success, paper-cadence best",
            "dwell (s), last-10 median",
            "dwell (s), final",
            "dwell (s), best of all",
            "dwell (s), best.pt on the test bank",
        ]
        + (["P_pR, paper-cadence best", "P_v, paper-cadence best"] if occ else [])
        + ["paper success, dwell (s)"]
    )
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        paper = PAPER_TEXT.get((experiment, r["variant"], r["beta"]), {}).get(r["task"])
        paper_cell = "-" if paper is None else ", ".join("-" if v is None else f"{v:g}" for v in paper)
        steps = " ".join(f"{int(s) / 1e6:.1f}M" if int(s) >= 10**5 else s for s in r["env_steps"].split())
        cells = [
            r["task"],
            r["variant"],
            f"{r['beta']:g}",
            r["seeds"],
            r["iterations"],
            steps,
            f"{r['wall_min']:.1f}",
            fmt(r["cadence_dwell_mean"], r["cadence_dwell_std"]),
            fmt(r["cadence_success_mean"], r["cadence_success_std"], 3),
            fmt(r["last10_dwell_mean"], r["last10_dwell_std"]),
            fmt(r["final_dwell_mean"], r["final_dwell_std"]),
            fmt(r["best_dwell_mean"], r["best_dwell_std"]),
            fmt(r["test_dwell_mean"], r["test_dwell_std"]),
        ]
        if occ:
            cells += [fmt(r[f"cadence_{k}_mean"], r[f"cadence_{k}_std"], 3) for k in OCCUPANCY_KEYS]
        lines.append("| " + " | ".join(cells + [paper_cell]) + " |")
    lines.append("")
    lines.append(
        "Mean ± population std over seeds. Paper-cadence best: the best of 16 evaluations evenly spaced over the "
        "run, as the paper's checkpoints (the headline); last-10 median: the median of the last 10 evaluations; "
        "final: the last; best of all: the best over every evaluation (biased upward); test bank: best.pt on the "
        "held-out bank ('-' for records made before it)."
    )
    if experiment in PAPER_NOTES:
        lines.append(PAPER_NOTES[experiment] + ".")
    return "\n".join(lines) + "\n"


def band(ax, x, mean, std, per_seed=None, bounds=(0.0, None), **style):
    """Mean line with a +- std band cut to the metric's range `bounds` (dwell >= 0, rates in [0, 1]), and each
    seed's value as a point beside it."""
    mean, std = np.asarray(mean, float), np.asarray(std, float)
    (line,) = ax.plot(x, mean, marker="o", markersize=4, **style)  # markers: a one-beta grid is still visible
    lo, hi = bounds
    ax.fill_between(
        x, np.clip(mean - std, lo, hi), np.clip(mean + std, lo, hi), color=line.get_color(), alpha=0.2, linewidth=0
    )
    if per_seed is not None:
        for xi, values in zip(x, per_seed):
            offsets = np.linspace(-0.12, 0.12, len(values)) if len(values) > 1 else np.zeros(1)
            ax.scatter(xi + offsets, values, s=9, color=line.get_color(), alpha=0.6, linewidths=0, zorder=3)
    return line


def beta_axis(ax, betas):
    ax.set_xticks(range(len(betas)), [f"{b:g}" for b in betas])
    ax.set_xlabel("β")


def panels(plt, n: int, width: float = 3.6, height: float = 2.8):
    """n panels, at most 4 per row; unused panels hidden."""
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


def plot_fig2(plt, rows, path):
    """Fig. 2: per task, dwell (blue solid) and success (green dashed) vs beta, mean +- population std."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = panels(plt, len(tasks))
    for ax, task in zip(axes.flat, tasks):
        rs = sorted((r for r in rows if r["task"] == task), key=lambda r: r["beta"])
        x = range(len(rs))
        band(
            ax,
            x,
            [r["cadence_dwell_mean"] for r in rs],
            [r["cadence_dwell_std"] for r in rs],
            [r["cadence_dwell_per_seed"] for r in rs],
            color="tab:blue",
            label="dwell",
        )
        ax.set_ylabel("dwell (s), paper-cadence best", color="tab:blue")
        ax2 = ax.twinx()
        band(
            ax2,
            x,
            [r["cadence_success_mean"] for r in rs],
            [r["cadence_success_std"] for r in rs],
            [r["cadence_success_per_seed"] for r in rs],
            bounds=(0.0, 1.0),
            color="tab:green",
            linestyle="--",
            label="success",
        )
        ax2.set_ylim(-0.05, 1.05)
        ax2.set_ylabel("success rate", color="tab:green")
        beta_axis(ax, [r["beta"] for r in rs])
        seeds = sorted({r["n_seeds"] for r in rs})
        ax.set_title(f"{task} ({seeds[0] if len(seeds) == 1 else f'{seeds[0]}-{seeds[-1]}'} seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig3(plt, rows, path):
    """Fig. 3: bars of dwell (left) and success (right) at the paper-cadence best, full vs no-velocity, per task."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(max(6, 1.6 * len(tasks)) * 2, 3.2), squeeze=False)
    width = 0.38
    metrics = (("cadence_dwell", "dwell (s), paper-cadence best"), ("cadence_success", "success rate"))
    for ax, (metric, ylabel) in zip(axes[0], metrics):
        for j, (variant, color) in enumerate((("full", "tab:blue"), ("no-velocity", "tab:orange"))):
            vals = [next((r for r in rows if r["task"] == t and r["variant"] == variant), None) for t in tasks]
            xs = [i + (j - 0.5) * width for i in range(len(tasks))]
            means = np.array([v[f"{metric}_mean"] if v else np.nan for v in vals])
            stds = np.array([v[f"{metric}_std"] if v else 0.0 for v in vals])
            hi = 1.0 if metric == "cadence_success" else np.inf  # error bars stay inside the metric's range
            ax.bar(
                xs,
                means,
                width,
                yerr=[np.minimum(stds, np.nan_to_num(means)), np.minimum(stds, hi - np.nan_to_num(means))],
                capsize=3,
                color=color,
                label=variant,
            )
            for xi, v in zip(xs, vals):  # each seed as a point
                if v:
                    seed_values = v[f"{metric}_per_seed"]
                    ax.scatter(
                        xi + np.linspace(-0.1, 0.1, len(seed_values)),
                        seed_values,
                        s=9,
                        color="black",
                        alpha=0.6,
                        linewidths=0,
                        zorder=3,
                    )
        ax.set_xticks(range(len(tasks)), tasks)
        ax.set_ylabel(ylabel)
    axes[0][1].set_ylim(0, 1.05)
    fig.legend(*axes[0][0].get_legend_handles_labels(), loc="upper center", ncol=2)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_over_beta(plt, rows, path, metrics, variants):
    """Figs. 4 and 6: metric vs beta, one curve per condition (mean +- population std). Several tasks (Fig. 4): a
    row per metric, a column per task; one task (Fig. 6): one row, a column per metric."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    betas = sorted({r["beta"] for r in rows})
    layout = [[(tasks[0], m) for m in metrics]] if len(tasks) == 1 else [[(t, m) for t in tasks] for m in metrics]
    fig, axes = plt.subplots(
        len(layout), len(layout[0]), figsize=(3.8 * len(layout[0]), 2.9 * len(layout)), squeeze=False
    )
    for i, line in enumerate(layout):
        for j, (task, (metric, ylabel)) in enumerate(line):
            ax = axes[i][j]
            for variant, style in variants:
                rs = sorted((r for r in rows if r["task"] == task and r["variant"] == variant), key=lambda r: r["beta"])
                if rs:
                    band(
                        ax,
                        [betas.index(r["beta"]) for r in rs],
                        [r[f"{metric}_mean"] for r in rs],
                        [r[f"{metric}_std"] for r in rs],
                        [r[f"{metric}_per_seed"] for r in rs],
                        bounds=(0.0, None if metric.endswith("dwell") else 1.0),
                        label=variant,
                        **style,
                    )
            beta_axis(ax, betas)
            ax.set_ylabel(ylabel)
            ax.set_title(task if len(tasks) > 1 else ylabel)
            ax.legend(fontsize=8)
    if len(tasks) == 1:
        fig.suptitle(tasks[0])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def read_curve(path: str, column: str) -> np.ndarray:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    out = np.full(max((int(r["iteration"]) for r in rows), default=-1) + 1, np.nan)
    for r in rows:
        value = r.get(column, "")
        out[int(r["iteration"])] = float(value) if value not in ("", None) else np.nan
    return out


def training_curves(records: List[dict], window: int) -> List[dict]:
    """App. C: per (task, condition, beta) and iteration, the across-seed mean and std of the smoothed return and
    value loss (each seed smoothed first)."""
    groups = {}
    for r in records:
        groups.setdefault((r["task"], r["variant"], r["beta"]), []).append(r)
    curves = []
    for (task, variant, beta), rs in groups.items():
        entry = dict(task=task, variant=variant, beta=beta)
        for column in ("mean_return", "value_loss"):
            smoothed = [moving_average(read_curve(r["curves"], column), window) for r in rs]
            entry[column] = seed_mean_std(smoothed)
        curves.append(entry)
    return curves


def plot_training(plt, curves, column, ylabel, title, path, log_y=False):
    """App. C: one panel per task, one curve per (condition, beta): smoothed per seed, then mean +- std over seeds.
    log_y (value loss, >= 0): log axis, the band's lower edge cut at a tenth of the panel's smallest mean."""
    order = list(ppo_stabilize.TASKS)
    tasks = sorted(dict.fromkeys(c["task"] for c in curves), key=lambda t: (order.index(t) if t in order else 99, t))
    fig, axes = panels(plt, len(tasks), width=4.2, height=3.0)
    cmap = plt.get_cmap("viridis")
    variants = list(dict.fromkeys(c["variant"] for c in curves))
    for ax, task in zip(axes.flat, tasks):
        cs = sorted((c for c in curves if c["task"] == task), key=lambda c: (variants.index(c["variant"]), c["beta"]))
        betas = sorted({c["beta"] for c in cs})
        means = np.concatenate([c[column][0] for c in cs])
        floor = np.nanmin(means[means > 0]) / 10 if log_y and (means > 0).any() else -np.inf
        for c in cs:
            mean, std, _ = c[column]
            color = cmap(betas.index(c["beta"]) / max(1, len(betas) - 1) * 0.85)
            style = ["-", "--", ":", "-."][variants.index(c["variant"]) % 4]
            (line,) = ax.plot(
                np.arange(len(mean)),
                mean,
                color=color,
                linestyle=style,
                label=f"{c['variant']} β={c['beta']:g}" if len(variants) > 1 else f"β={c['beta']:g}",
            )
            ax.fill_between(
                np.arange(len(mean)), np.maximum(mean - std, floor), mean + std, color=color, alpha=0.15, linewidth=0
            )
        if log_y:
            ax.set_yscale("log")
        ax.set_title(task)
        ax.set_xlabel("iteration")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(args: Report) -> int:
    experiment = args.experiment
    if experiment not in GRIDS:
        raise SweepError(f"unknown experiment {experiment!r}; choose one of: {', '.join(GRIDS)}")
    if args.smooth < 1 or args.smooth % 2 == 0:
        raise SweepError(f"--smooth must be an odd number >= 1 (a centred window), got {args.smooth}")
    if args.preset is not None and args.preset not in ppo_stabilize.PRESETS:
        raise SweepError(f"unknown --preset {args.preset!r}; choose one of: {', '.join(ppo_stabilize.PRESETS)}")
    records = load_records(experiment, args)
    problem = ppo_stabilize.output_dir_problem(os.path.join(ROOT, args.results_dir, experiment))
    if problem:  # the figures and tables are written beside the records
        raise SweepError(f"--results-dir {args.results_dir}: {os.path.join(args.results_dir, experiment)}: {problem}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = os.path.join(ROOT, args.results_dir, experiment)
    base = os.path.join(out, FIGURE_FILES[experiment])
    rows = aggregate(experiment, records)
    write_csv(base + ".csv", rows)
    with open(os.path.join(out, "table.md"), "w") as f:
        f.write(markdown_table(experiment, rows))
    if experiment == "beta":
        plot_fig2(plt, rows, base + ".png")
    elif experiment == "no-velocity":
        plot_fig3(plt, rows, base + ".png")
    elif experiment == "cap":
        plot_over_beta(
            plt,
            rows,
            base + ".png",
            (("cadence_dwell", "dwell (s), paper-cadence best"), ("cadence_success", "success rate")),
            (("raw", dict(color="tab:red")), ("capped", dict(color="tab:blue", linestyle="--"))),
        )
    else:
        plot_over_beta(
            plt,
            rows,
            base + ".png",
            (
                ("cadence_dwell", "dwell (s), paper-cadence best"),
                ("cadence_success", "success rate"),
                *((f"cadence_{k}", k) for k in OCCUPANCY_KEYS),
            ),
            (("Full", dict(color="tab:blue")), ("Partial", dict(color="tab:orange", linestyle="--"))),
        )
    curves = training_curves(records, args.smooth)
    curve_rows = []
    for c in curves:
        (rm, rsd, _), (vm, vsd, n) = c["mean_return"], c["value_loss"]
        for it in range(len(rm)):
            curve_rows.append(
                dict(
                    task=c["task"],
                    variant=c["variant"],
                    beta=c["beta"],
                    iteration=it,
                    n_seeds=int(n[it]),
                    return_mean=rm[it],
                    return_std=rsd[it],
                    value_loss_mean=vm[it],
                    value_loss_std=vsd[it],
                )
            )
    write_csv(os.path.join(out, "appc_curves.csv"), curve_rows)
    how = f"each seed smoothed by a centred {args.smooth}-iteration moving average, then mean ± std over seeds"
    plot_training(
        plt,
        curves,
        "mean_return",
        "mean return",
        f"training return (eq. appendix_mean_return); {how}",
        os.path.join(out, "appc_return.png"),
    )
    plot_training(
        plt,
        curves,
        "value_loss",
        "value loss",
        f"value loss (eq. appendix_value_loss); {how}",
        os.path.join(out, "appc_value_loss.png"),
        log_y=True,
    )
    n_fail = (
        sum(1 for _ in open(os.path.join(out, "failures.jsonl")))
        if os.path.exists(os.path.join(out, "failures.jsonl"))
        else 0
    )
    rel = shown(out)
    print(
        f"{experiment}: {len(records)} records, {len(rows)} points -> {rel}/{FIGURE_FILES[experiment]}.csv/.png, "
        f"{rel}/table.md, {rel}/appc_curves.csv, appc_return.png, appc_value_loss.png"
        + (f" ({n_fail} failed attempts logged in failures.jsonl)" if n_fail else "")
    )
    print(markdown_table(experiment, rows), end="")
    return 0


# ----------------------------------------------------------------------------------------------------------------
# Collect: runs outside the grids, one row per condition (the physics checks, the planar beta = 0 runs)
# ----------------------------------------------------------------------------------------------------------------
RECORD_FILES = ("summary.json", "eval.jsonl", "metrics.csv", "config.json", "curves.csv")


def condition(summary: dict, config: dict, args: Collect) -> str:
    """The table row of a run: its task and physics variant, plus its beta, observation and cap where those vary."""
    label = summary["task"]
    if config.get("speed_limit") is not None:
        label += f"_vmax{config['speed_limit']:g}"
    if config.get("cart_damping") is not None:
        label += f"_damp{config['cart_damping']:g}"
    if args.beta is None:
        label += f" β={summary['beta']:g}"
    if args.obs == "any":
        label += f" ({summary['obs']})"
    if args.any_cap:
        label += f" (cap {'none' if summary['velocity_cap'] is None else format(summary['velocity_cap'], 'g')})"
    return label


def collect_runs(args: Collect) -> Dict[str, List[dict]]:
    """The summaries kept by the filters, per condition; their record files are copied to <out>/<run name>/."""
    for folder in args.runs_dir:
        if not os.path.isdir(folder):
            raise SweepError(f"--runs-dir {folder} is not a folder")
    by_condition = {}
    for folder in args.runs_dir:
        for name in sorted(os.listdir(folder)):
            summary = read_json(os.path.join(folder, name, "summary.json"))
            if summary is None or (args.name_prefix and not name.startswith(args.name_prefix)):
                continue
            config = read_json(os.path.join(folder, name, "config.json")) or {}
            if (
                summary["preset"] != args.preset
                or args.beta not in (None, summary["beta"])
                or args.obs not in ("any", summary["obs"])
                or not (args.any_cap or summary["velocity_cap"] == args.velocity_cap)
                or (args.seeds is not None and summary["seed"] not in args.seeds)
            ):
                continue
            dest = os.path.join(args.out, name)
            if os.path.abspath(dest) != os.path.abspath(os.path.join(folder, name)):
                os.makedirs(dest, exist_ok=True)
                for file in RECORD_FILES:
                    if os.path.exists(os.path.join(folder, name, file)):
                        shutil.copy(os.path.join(folder, name, file), os.path.join(dest, file))
            stats = ppo_stabilize.run_statistics(run_folder_evaluations(os.path.join(folder, name)))
            by_condition.setdefault(condition(summary, config, args), []).append(dict(summary, stats=stats))
    return by_condition


def run_folder_evaluations(folder: str) -> List[dict]:
    """A run folder's or record's evaluations in iteration order: eval.jsonl, else curves.csv's eval_* columns."""
    path = os.path.join(folder, "eval.jsonl")
    if os.path.exists(path):
        with open(path) as f:
            lines = [json.loads(line) for line in f if line.strip()]
        evals = [e for e in lines if "iteration" in e and "dwell" in e]
        if evals:
            return sorted(evals, key=lambda e: e["iteration"])
    curves = os.path.join(folder, "curves.csv")
    return evaluations_from_curves(curves) if os.path.exists(curves) else []


def collect_table(by_condition: Dict[str, List[dict]]) -> Tuple[dict, str]:
    """(table.json's rows, table.md): per condition, mean +- population std over seeds of the paper-cadence best,
    the last-10 median, the final and the best of all evaluations, beside the paper's beta = 0 numbers where the runs
    are the paper's beta = 0 full-observation ones."""
    table, lines = (
        {},
        [
            "| task | seeds | env steps | wall-clock per run | paper-cadence best success "
            "| paper-cadence best dwell (s) | last-10 median dwell (s) | final success | final dwell (s) "
            "| best of all dwell (s) | paper success | paper dwell (s) |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ],
    )
    fmt3 = lambda ms, d=3: f"{ms[0]:.{d}f} ± {ms[1]:.{d}f}"  # noqa: E731
    for label, runs in by_condition.items():
        row = dict(
            seeds=sorted(r["seed"] for r in runs),
            env_steps=runs[0]["env_steps"],
            wall_s=mean_std([r["wall_s"] for r in runs]),
            machine=runs[0]["machine"],
        )
        for which in ("final", "best"):
            row[f"{which}_success"] = mean_std([r[which]["success_rate"] for r in runs])
            row[f"{which}_dwell"] = mean_std([r[which]["dwell"] for r in runs])
        for which, statistic in (("cadence", "paper_cadence_best"), ("last10", "last10_median")):
            for key, short in (("success_rate", "success"), ("dwell", "dwell")):
                row[f"{which}_{short}"] = mean_std([(r["stats"][statistic] or {}).get(key, math.nan) for r in runs])
        table[label] = row
        beta0 = runs[0]["obs"] == "full" and runs[0]["beta"] == 0
        paper = PAPER_TEXT[("beta", "full", 0.0)].get(runs[0]["task"], ("-", "-")) if beta0 else ("-", "-")
        lines.append(
            f"| {label} | {','.join(map(str, row['seeds']))} | {row['env_steps'] / 1e6:.1f}M | "
            f"{row['wall_s'][0] / 60:.1f} min | {fmt3(row['cadence_success'])} | {fmt3(row['cadence_dwell'], 2)} | "
            f"{fmt3(row['last10_dwell'], 2)} | {fmt3(row['final_success'])} | {fmt3(row['final_dwell'], 2)} | "
            f"{fmt3(row['best_dwell'], 2)} | {paper[0]} | {paper[1]} |"
        )
    return table, "\n".join(lines) + "\n"


def collect(args: Collect) -> int:
    table, markdown = collect_table(collect_runs(args))
    os.makedirs(args.out, exist_ok=True)
    for file, text in (("table.json", json.dumps(table, indent=2)), ("table.md", markdown)):
        with open(os.path.join(args.out, file + ".tmp"), "w") as f:
            f.write(text)
        os.replace(os.path.join(args.out, file + ".tmp"), os.path.join(args.out, file))
    print(markdown, end="")
    return 0


# ----------------------------------------------------------------------------------------------------------------
def main(argv=None) -> int:
    args = ppo_stabilize.parse_cli(Cli, argv)
    if isinstance(args, (GridArgs, Report)):  # folder flags: from the current folder, as ppo_stabilize.py's
        args.results_dir = os.path.abspath(args.results_dir)
    if isinstance(args, GridArgs) and args.backend == "local":
        args.runs_dir = os.path.abspath(args.runs_dir)
    try:
        if isinstance(args, Report):
            return report(args)
        if isinstance(args, Collect):
            return collect(args)
        return run_grid(EXPERIMENT_OF[type(args)], args)
    except SweepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
