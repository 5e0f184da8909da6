# sweep.py: the paper's experiment grids as grids of ppo_stabilize.py runs, each run a Ray task.
#
# "Sufficiency of Zeroth-Order Reward Shaping for Policy Gradient in Stabilization Control" (ICLR 2027):
#   beta          Fig. 2  (fig:beta_sweep): dwell and success vs beta, full observation, per task
#   no-velocity   Fig. 3  (fig:no_obs): beta = 0, full vs no-velocity observation, per task
#   cap           Fig. 4  (fig:clipping_performance): Pendubot and Franka over beta, raw vs capped c = 4 (eq. 3)
#   completeness  Fig. 6  (fig:completeness): Franka Full vs Partial target over beta (dwell, success, P_pR, P_v)
#
#   python sweep.py beta --tasks cartpole pendubot --seeds 0 1 2      # a private Ray instance on this machine
#   python sweep.py beta --iterations 100 --dry-run                   # what would run, and what is finished
#   python sweep.py cap --address head-node:6379                      # the same grid on a Ray cluster
#   python analysis/grid_tables.py report beta --results-dir runs/records  # the figures and tables of its records
#
# Every grid point is `python ppo_stabilize.py <flags> --sim-threads k --torch-threads k --no-progress`, the command
# a user runs, so a point is finished when ppo_stabilize.py would say so (same resolved config -> same run folder
# runs/<name>/ with its summary.json). Running the same grid command again skips finished points and resumes
# interrupted ones from their checkpoints. Each finished point leaves a small record, <results-dir>/<experiment>/<run
# name>/{summary.json, config.json, curves.csv} (default runs/records; the committed ones: --results-dir results);
# analysis/grid_tables.py reads only those.
# Each run is a Ray task (--threads-per-run CPUs, --gpus-per-run GPUs); Ray schedules them and starts a crashed one
# again (--retries). Layout: Args -> grid table -> grid expansion and checks -> one run -> Ray -> records -> grid loop.
import contextlib
import csv
import dataclasses
import glob
import json
import logging
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Annotated, Dict, List, Literal, Optional, Tuple, Union, get_args

import numpy as np
import tyro
from tqdm import tqdm

import ppo_stabilize
from stabilize_utils import records
from stabilize_utils.cli import ROOT, ConfigError, parse_cli, real_path, torch_device, unwritable_reason
from stabilize_utils.records import compact_number, display_path, read_json, read_text

ExperimentName = Literal["beta", "no-velocity", "cap", "completeness"]  # the grids of GRIDS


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
    """override the size of the selection and test banks of every run (enters the run's config and name; the paper
    uses 128)"""
    compile: Optional[bool] = None
    """'True': every run with ppo_stabilize.py --compile True (enters the run's config and name, as the overrides)"""
    address: Optional[str] = None
    """the Ray cluster to join: host:port of its head, ray://host:port or 'auto' (the one `ray start` left here);
    None: a private Ray instance on this machine. A cluster with token authentication needs RAY_AUTH_MODE=token (Ray's
    rule)"""
    jobs: Optional[int] = None
    """runs at once on this machine: the private Ray instance's CPUs are --jobs x --threads-per-run (None: CPU cores
    // --threads-per-run); with --address, Ray runs as many as the cluster's CPUs and GPUs hold"""
    threads_per_run: int = 1
    """MuJoCo and torch threads of each run (also OMP_NUM_THREADS); the CPUs its Ray task asks for"""
    gpus_per_run: float = 0.0
    """GPUs a Ray task asks for (fractions share a GPU); use with --device cuda"""
    device: str = "cpu"
    """torch device of every run (ppo_stabilize.py --device; not part of the run's config)"""
    retries: int = 2
    """Ray starts a crashed run again up to this many times (max_retries), while the others go on"""
    runs_dir: str = "runs"
    """run folders (checkpoints, logs; not committed); relative: from the current folder (ray: the repository's)"""
    results_dir: Optional[str] = None
    """records: <results-dir>/<experiment>/<run>/ (None: <runs-dir>/records; the committed grids: --results-dir
    results)"""
    dry_run: bool = False
    """list the grid points, which are finished and the commands of the others; run and write nothing"""
    progress: bool = True
    """show a progress bar over the grid (done / failed / running / left)"""
    script: str = "ppo_stabilize.py"
    """expert/testing: the training script of each point (ppo_stabilize.py's flags; tests use a stand-in that fails)"""

    def __post_init__(self):  # records go beside the runs unless --results-dir names the committed ones
        self.results_dir = self.results_dir or os.path.join(self.runs_dir, "records")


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


EXPERIMENT_OF = {Beta: "beta", NoVelocity: "no-velocity", Cap: "cap", Completeness: "completeness"}
Cli = Union[tuple(Annotated[cls, tyro.conf.subcommand(name)] for cls, name in EXPERIMENT_OF.items())]


# Grid table. One row per experiment: its figure, its default tasks (None: every task of ppo_stabilize.TASKS), its
# beta grid and its conditions (the ppo_stabilize.py flags that distinguish the curves of one figure).
# beta spans zero, small, moderate and dominant penalties, one grid for every task (docs/sweep.md, Implementation
# details 1); Fig. 6's adds the paper's 1e-3 and stops at 1. At beta = 0 the capped reward is the raw one, so `cap`
# trains beta = 0 once (raw) and the report draws both curves from it (same_at_beta0).
BETAS = (0.0, 0.01, 0.1, 1.0, 10.0)
COMPLETENESS_BETAS = (0.0, 1e-3, 0.01, 0.1, 1.0)
VELOCITY_CAP = 4.0  # eq. 3 (eq:main_velocity_cap): c = 4


@dataclass(frozen=True)
class Experiment:
    figure: str
    tasks: Optional[Tuple[str, ...]]  # None: every task in ppo_stabilize.TASKS
    betas: Tuple[float, ...]
    conditions: Tuple[Tuple[str, Dict[str, object]], ...]  # (label, ppo_stabilize.Args fields); None = the default
    same_at_beta0: Tuple[str, ...] = ()  # conditions whose beta = 0 point is the first condition's run


FULL = {"obs": "full"}
RAW, CAPPED = dict(FULL, velocity_cap=None), dict(FULL, velocity_cap=VELOCITY_CAP)
TARGETS = (("Full", dict(FULL, franka_target="full")), ("Partial", dict(FULL, franka_target="partial")))
GRIDS: Dict[str, Experiment] = {
    "beta": Experiment("Fig. 2", None, BETAS, (("full", FULL),)),
    "no-velocity": Experiment("Fig. 3", None, (0.0,), (("full", FULL), ("no-velocity", {"obs": "no-velocity"}))),
    "cap": Experiment("Fig. 4", ("pendubot", "franka"), BETAS, (("raw", RAW), ("capped", CAPPED)), ("capped",)),
    "completeness": Experiment("Fig. 6", ("franka",), COMPLETENESS_BETAS, TARGETS),
}
assert tuple(GRIDS) == get_args(ExperimentName) == tuple(EXPERIMENT_OF.values())
BUDGET_FIELDS = ("iterations", "num_envs", "num_steps", "checkpoint_interval", "eval_bank_size", "compile")  # trials


# Grid expansion and checks: everything is validated (tasks, flags, every point's resolved config) before any run.
@dataclass
class Point:
    experiment: str
    task: str
    condition: str
    beta: float
    seed: int
    argv: List[str]  # ppo_stabilize.py flags that define the run (its config)
    cfg: dict  # ppo_stabilize.resolve_config of exactly those flags
    name: str  # ppo_stabilize.default_run_name(cfg): the run folder and the record folder

    def label(self) -> str:
        return f"{self.task} {self.condition} beta={self.beta:g} seed={self.seed}"


def flag(field: str) -> str:
    return "--" + field.replace("_", "-")


def check_grid_args(args: GridArgs):
    if args.address is not None and args.jobs is not None:
        raise ConfigError(
            "--jobs sizes the private Ray instance; with --address, Ray runs as many runs as the cluster holds "
            "(each asks for --threads-per-run CPUs and --gpus-per-run GPUs)"
        )
    if not args.seeds or len(set(args.seeds)) != len(args.seeds):
        raise ConfigError(f"--seeds needs one or more distinct seeds, got {' '.join(map(str, args.seeds))}")
    if args.betas is not None and (not args.betas or len(set(args.betas)) != len(args.betas)):
        raise ConfigError("--betas needs one or more distinct values")
    for name, value in (("threads_per_run", args.threads_per_run), ("jobs", args.jobs)):
        if value is not None and value < 1:
            raise ConfigError(f"{flag(name)} must be >= 1, got {value}")
    if args.retries < 0 or args.gpus_per_run < 0:
        raise ConfigError(f"--retries and --gpus-per-run must be >= 0, got {args.retries}, {args.gpus_per_run}")
    if not os.path.isfile(os.path.join(ROOT, args.script)):
        raise ConfigError(f"--script {args.script}: no such file")
    # the driver writes the records; the runs folder here only with a private instance (a cluster's: on its nodes)
    for name in ("results_dir",) + (("runs_dir",) if args.address is None else ()):
        if problem := unwritable_reason(os.path.join(ROOT, getattr(args, name))):
            folder = f"{flag(name)} {getattr(args, name)}"
            raise ConfigError(f"{folder}: {problem}; give a writable directory, or one that can be created")
    torch_device(args.device, here=args.address is None)  # a cluster's nodes have devices of their own


def expand_grid(experiment: str, args: GridArgs) -> List[Point]:
    """The grid's points, seed-major (every point of seed 0, then of seed 1, ...), so a grid stopped early has whole
    figures with fewer seeds. Raises ConfigError before anything runs."""
    grid = GRIDS[experiment]
    check_grid_args(args)
    tasks = list(dict.fromkeys(args.tasks if args.tasks is not None else grid.tasks or ppo_stabilize.TASKS))
    for task in (t for t in tasks if t not in ppo_stabilize.TASKS):  # Args built in Python skip tyro's check
        raise ConfigError(f"{experiment}: unknown task {task!r}; choose one of: {', '.join(ppo_stabilize.TASKS)}")
    fields = {f.name for f in dataclasses.fields(ppo_stabilize.Args)}
    for label, field in ((label, f) for label, flags in grid.conditions for f in flags if f not in fields):
        raise ConfigError(
            f"{experiment}: ppo_stabilize.py has no {flag(field)} flag (the {label!r} condition needs it)"
        )
    budget = [x for f in BUDGET_FIELDS if getattr(args, f) is not None for x in (flag(f), str(getattr(args, f)))]
    betas = tuple(float(b) for b in (args.betas if args.betas is not None else grid.betas))
    points = []
    for seed in args.seeds:
        for task in tasks:
            for label, flags in grid.conditions:
                for beta in betas:
                    if beta == 0.0 and label in grid.same_at_beta0:
                        continue  # the first condition's beta = 0 run is this point too
                    argv = ["--task", task, "--beta", repr(beta), "--seed", str(seed), "--preset", args.preset]
                    argv += [x for f, v in flags.items() if v is not None for x in (flag(f), str(v))] + budget
                    try:
                        cfg = ppo_stabilize.resolve_config(tyro.cli(ppo_stabilize.Args, args=argv))
                    except ConfigError as exc:
                        raise ConfigError(f"{experiment}: {task} {label} beta={beta:g} seed={seed}: {exc}") from None
                    name = ppo_stabilize.default_run_name(cfg)
                    points.append(Point(experiment, task, label, beta, seed, argv, cfg, name))
    return points


def runtime_flags(args: GridArgs) -> List[str]:
    k = str(args.threads_per_run)  # not part of the run's config: the same run on any machine, thread count, device
    flags = ["--runs-dir", args.runs_dir, "--sim-threads", k, "--torch-threads", k]
    return flags + ["--no-progress", "--device", args.device]


# One run, a Ray task on any node: the training script as a child, logged to <runs-dir>/<name>.log (one block per
# attempt); it returns the record files as text for the driver to write (no shared filesystem). A crash: RunFailed.
RECORD_SOURCES = ("summary.json", "config.json", "metrics.csv", "eval.jsonl")
# Started as `python -c UNBLOCK_SIGINT script flags...`, which becomes `python script flags...` (exec): a Ray worker
# blocks SIGINT and a blocked signal stays blocked across exec, which would make the run deaf to stop_child.
UNBLOCK_SIGINT = "import os, signal, sys; signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT}); "
UNBLOCK_SIGINT += (
    "signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.executable, [sys.executable] + sys.argv[1:])"
)


class RunFailed(Exception):
    """A run that exited non-zero or left no summary; args[0]: returncode, host, log, error (the log's tail)."""

    def __str__(self) -> str:  # one line in Ray's retry notice
        return f"exit status {self.args[0]['returncode']} on {self.args[0]['host']}; log: {self.args[0]['log']}"


def read_run_files(run_dir: str) -> Dict[str, str]:
    return {n: read_text(os.path.join(run_dir, n)) for n in RECORD_SOURCES if os.path.exists(os.path.join(run_dir, n))}


def stop_child(proc: subprocess.Popen, grace_s: float = 30.0):
    """SIGINT (what Ctrl-C gives a single run: its checkpoints are written atomically), then SIGKILL."""
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGKILL, 10.0)):
        with contextlib.suppress(ProcessLookupError, subprocess.TimeoutExpired):
            if proc.poll() is None:
                os.killpg(proc.pid, sig)  # the child leads its own process group (start_new_session)
                proc.wait(timeout=wait_s)


def execute_run(job: dict) -> dict:
    """Run one grid point to the end. `job`: name, script, argv, workdir, runs_dir, threads. ray.cancel raises
    KeyboardInterrupt here: the run is stopped (it resumes from its checkpoint next time)."""
    runs_dir = os.path.join(job["workdir"], job["runs_dir"])
    os.makedirs(runs_dir, exist_ok=True)
    log_path = os.path.join(runs_dir, job["name"] + ".log")
    k = str(job["threads"])
    env = dict(os.environ, OMP_NUM_THREADS=k, MKL_NUM_THREADS=k, OPENBLAS_NUM_THREADS=k)
    cmd = [sys.executable, job["script"], *job["argv"]]
    result = dict(host=socket.gethostname(), log=log_path)
    with open(log_path, "a") as log:
        log.write(f"=== sweep attempt, {time.strftime('%Y-%m-%d %H:%M:%S')} on {result['host']}: {shlex.join(cmd)}\n")
        log.flush()
        streams = dict(stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
        argv = [sys.executable, "-c", UNBLOCK_SIGINT, *cmd[1:]]
        proc = subprocess.Popen(argv, cwd=job["workdir"], env=env, start_new_session=True, **streams)
        try:
            while (returncode := proc.poll()) is None:  # poll: ray.cancel's KeyboardInterrupt comes between bytecodes
                time.sleep(0.5)
        except BaseException:  # Ctrl-C / ray.cancel: stop the run (it resumes from its checkpoint next time)
            stop_child(proc)
            raise
    files = read_run_files(os.path.join(runs_dir, job["name"])) if returncode == 0 else {}
    if returncode == 0 and "summary.json" in files and "config.json" in files:
        return dict(result, files=files)
    tail = "\n".join(read_text(log_path, errors="replace").splitlines()[-15:]).strip()
    error = tail if returncode != 0 else "exited 0 but left no summary.json/config.json"
    raise RunFailed(dict(result, returncode=returncode, error=error))


# Ray: join a cluster, or start a private instance on this machine. Ray schedules the runs: each asks for
# --threads-per-run CPUs, and a private instance has CPUs for --jobs runs.
def runs_at_once(args: GridArgs) -> int:
    """A private instance's runs at once: --jobs, by default CPU cores // --threads-per-run."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return args.jobs or max(1, cores // args.threads_per_run)


def resolve_ray_address(address: str) -> str:
    """host:port to join, checked with a plain TCP connect: one clear line for an unreachable head instead of Ray's
    own retries (minutes of log lines). 'auto' ($RAY_ADDRESS, or the cluster `ray start` left here) is Ray's to find."""
    if address == "auto":
        return address
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--address {address!r}: expected host:port, ray://host:port or auto")
    try:
        socket.create_connection((host, int(port)), timeout=5.0).close()
    except OSError as exc:
        raise ConfigError(f"--address {address}: no Ray cluster reachable ({exc.strerror or exc})") from None
    return address


def init_ray(ray, **kwargs):
    """ray.init, quiet (the runs log to their own files)."""
    ray.init(**kwargs, log_to_driver=False, logging_level=logging.WARNING)


def start_local_ray(ray, num_cpus: int):
    """A private Ray instance with `num_cpus` CPUs (address="local": a new instance even when $RAY_ADDRESS is set).
    Ray's defaults otherwise: its services listen on this machine's address, behind Ray's token authentication
    (unless RAY_AUTH_MODE=disabled)."""
    init_ray(ray, address="local", num_cpus=num_cpus, include_dashboard=False)


def connect_ray(args: GridArgs):
    """(ray, started here): the cluster at --address, or a private instance with room for --jobs runs; a Ray already
    started in this process (a notebook, the tests) is used as it is. Every node needs this project at the same path
    and the same Python environment; run folders and logs stay on the node, records come back to the driver."""
    import ray  # a requirement (requirements.txt); imported here, as it takes a second

    address = resolve_ray_address(args.address) if args.address is not None else None
    if ray.is_initialized():
        return ray, False
    try:
        if address is None:  # room for --jobs runs (default: as many as the cores hold)
            start_local_ray(ray, runs_at_once(args) * args.threads_per_run)
        else:
            init_ray(ray, address=address)
    except Exception as exc:
        why = f"{type(exc).__name__}: {(str(exc).strip().splitlines() or [''])[0]}"
        raise ConfigError(f"--address {args.address}: cannot join the Ray cluster ({why})") from None
    return ray, True


def task_outcome(ray, ref, retries: int) -> dict:
    """A finished task's result: ok with the run's files, interrupted (cancelled), or a failure to record."""
    try:
        return dict(ray.get(ref), ok=True)
    except ray.exceptions.TaskCancelledError:
        return dict(ok=False, interrupted=True)
    except ray.exceptions.RayError as exc:  # RunFailed after its retries, a lost worker or node
        cause = getattr(exc, "cause", None)
        why = f"{type(exc).__name__}: {(str(exc).strip().splitlines() or [''])[0]}"
        failure = cause.args[0] if type(cause).__name__ == "RunFailed" else dict(error=why)
        return dict(failure, ok=False, interrupted=False, attempts=retries + 1)


# Records: results/<experiment>/<run name>/ = summary.json and config.json (as ppo_stabilize.py wrote them) and
# curves.csv (per iteration: training metrics of metrics.csv joined with the evaluations of eval.jsonl as eval_*).
# Written into a temporary folder and renamed, so a record is whole or absent.
CURVE_FIELDS = ("iteration", "env_steps", "wall_s", "mean_return", "value_loss", "mean_episode_r0", "mean_r0")
CURVE_FIELDS += ("mean_e_v", "kl", "action_std", "diverged_total")
EVAL_SKIP = ("iteration", "env_steps", "wall_s")
RECORD_FILES = ("summary.json", "config.json", "curves.csv")


def curves_csv(metrics_text: str, eval_text: str) -> str:
    rows = list(csv.DictReader(metrics_text.splitlines()))
    evals = {int(e["iteration"]): e for e in map(json.loads, filter(str.strip, eval_text.splitlines()))}
    eval_keys = list(dict.fromkeys(k for e in evals.values() for k in e if k not in EVAL_SKIP))
    fields = [f for f in CURVE_FIELDS if rows and f in rows[0]]
    lines = [",".join(fields + [f"eval_{k}" for k in eval_keys])]
    for row in rows:
        e = evals.get(int(row["iteration"]), {})
        lines.append(",".join([compact_number(row[f]) for f in fields] + [compact_number(e.get(k)) for k in eval_keys]))
    return "\n".join(lines) + "\n"


def finished_files(point: Point, args: GridArgs) -> Tuple[Optional[str], Optional[Dict[str, str]]]:
    """Is this point finished? ('recorded', None): its record is here; ('runs', files): its run folder holds a
    summary with the same config (e.g. run before, by hand or by another grid); ('records', files): another
    experiment's record of the same run; (None, None): it has to run."""

    def same_run(folder: str, file: str) -> bool:  # `file` and the point's config in `folder`
        return os.path.exists(os.path.join(folder, file)) and read_json(f"{folder}/config.json") == point.cfg

    if same_run(os.path.join(ROOT, args.results_dir, point.experiment, point.name), "summary.json"):
        return "recorded", None
    run_dir = os.path.join(ROOT, args.runs_dir, point.name)
    if same_run(run_dir, "summary.json"):
        return "runs", read_run_files(run_dir)
    for path in (os.path.join(ROOT, args.results_dir, e, point.name) for e in GRIDS if e != point.experiment):
        if same_run(path, "curves.csv"):
            return "records", {name: read_text(os.path.join(path, name)) for name in RECORD_FILES}
    return None, None


def write_record(point: Point, args: GridArgs, files: Dict[str, str]):
    """Atomically write results/<experiment>/<name>/ from a finished run's files."""
    if json.loads(files["config.json"]) != point.cfg:
        raise ValueError(f"{point.name}: the run's config.json differs from the grid point's config")
    final = os.path.join(ROOT, args.results_dir, point.experiment, point.name)
    tmp = f"{final}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    curves = files.get("curves.csv") or curves_csv(files.get("metrics.csv", ""), files.get("eval.jsonl", ""))
    for name in RECORD_FILES:
        with open(os.path.join(tmp, name), "w") as f:
            f.write(curves if name == "curves.csv" else files[name])
    if os.path.exists(final):  # an incomplete record (e.g. written by hand): replace it
        shutil.rmtree(final)
    os.replace(tmp, final)


def record_failure(point: Point, args: GridArgs, result: dict):
    """results/<experiment>/failures.jsonl: a line per run that failed every attempt (last exit status, log tail)."""
    os.makedirs(os.path.join(ROOT, args.results_dir, point.experiment), exist_ok=True)
    line = dict(time=time.strftime("%Y-%m-%d %H:%M:%S"), run=point.name, task=point.task, condition=point.condition)
    line.update(beta=point.beta, seed=point.seed, attempts=result.get("attempts"), returncode=result.get("returncode"))
    line.update(host=result.get("host"), log=display_path(result["log"]) if result.get("log") else None)
    with open(os.path.join(ROOT, args.results_dir, point.experiment, "failures.jsonl"), "a") as f:
        f.write(json.dumps(dict(line, error=result.get("error", ""))) + "\n")


def estimated_core_hours(points: List[Point], threads_per_run: int) -> Tuple[float, List[str]]:
    """Core-hours the points would take: per point, the median wall_s of the committed records (results/) of its
    task and preset at the same iteration budget, times its threads; and the labels of points with no such record."""
    walls: Dict[Tuple[str, str, int], List[float]] = {}
    for path in glob.glob(os.path.join(ROOT, "results", "*", "*", "summary.json")):
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            with open(path) as f:
                summary = json.load(f)
            walls.setdefault((summary["task"], summary["preset"], summary["iterations"]), []).append(summary["wall_s"])
    hours, unknown = 0.0, []
    for p in points:
        recorded = walls.get((p.task, p.cfg["preset"], p.cfg["iterations"]))
        if recorded:
            hours += float(np.median(recorded)) * threads_per_run / 3600
        else:
            unknown.append(p.label())
    return hours, unknown


# The grid loop: skip finished points, submit the others as Ray tasks (at most --jobs at once), write each record as
# its run finishes, stop cleanly on Ctrl-C / SIGTERM keeping every finished record.
def run_grid(experiment: str, args: GridArgs) -> int:
    points = expand_grid(experiment, args)
    status = {p.name: finished_files(p, args) for p in points}
    todo = [p for p in points if status[p.name][0] is None]
    earlier = [p for p in points if status[p.name][0] in ("runs", "records")]
    finished = len(points) - len(todo)
    values = lambda xs: " ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in dict.fromkeys(xs))  # noqa
    grid = f"tasks {values(p.task for p in points)}; conditions {values(p.condition for p in points)}; beta "
    grid += f"{values(p.beta for p in points)}; seeds {values(p.seed for p in points)}"
    state = "to record" if args.dry_run else "recorded now"
    news = f" ({len(earlier)} finished in {args.runs_dir}/ or in another experiment's records: {state})"
    print(
        f"{experiment} ({GRIDS[experiment].figure}): {len(points)} runs ({grid}): {finished} finished, "
        f"{len(todo)} to run" + news * bool(earlier)
    )
    if args.dry_run:
        for p in points:
            print(f"  {'to run  ' if status[p.name][0] is None else 'finished'} {p.label():45s} {p.name}")
        for p in todo:
            print("  " + shlex.join(["python", args.script, *p.argv, *runtime_flags(args)]))
        hours, unknown = estimated_core_hours(todo, args.threads_per_run)
        print(
            f"estimate: {hours:.1f} core-hours for the {len(todo) - len(unknown)} run(s) to run whose task and preset "
            "have committed records (their median wall_s)" + f"; no estimate for {', '.join(unknown)}" * bool(unknown)
        )
        return 0
    ray, started_here = connect_ray(args) if todo else (None, False)  # joins (or fails, one line) before any write
    for p in earlier:
        write_record(p, args, status[p.name][1])
    if not todo:
        print(f"nothing to run; records in {os.path.join(args.results_dir, experiment)}/")
        return 0
    resources = ray.cluster_resources()
    private = " (private local instance)" if started_here and not args.address else ""
    print(
        f"ray at {ray.get_runtime_context().gcs_address}{private}, {resources.get('CPU', 0):g} CPUs, "
        f"{resources.get('GPU', 0):g} GPUs; each run asks for {args.threads_per_run} CPU(s), Ray runs as many at once "
        f"as they hold; logs: {os.path.join(args.runs_dir, '<run>.log')}"
    )
    if __name__ != "__main__":  # imported (tests, notebooks): ship this module's functions by value
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        ray.cloudpickle.register_pickle_by_value(records)  # execute_run's readers: no import of the utilities there
    run_resources = dict(num_cpus=args.threads_per_run, num_gpus=args.gpus_per_run)
    task = ray.remote(**run_resources, max_retries=args.retries, retry_exceptions=True)(execute_run)
    job = dict(script=args.script, workdir=ROOT, runs_dir=args.runs_dir, threads=args.threads_per_run)
    done, failed = 0, []
    bar = tqdm(total=len(points), initial=finished, desc=experiment, unit="run", disable=not args.progress)

    def finish(point: Point, result: dict):
        nonlocal done
        if result["ok"]:
            try:
                write_record(point, args, result["files"])
                done += 1
                return bar.update(1)
            except (ValueError, KeyError, OSError) as exc:
                result = dict(result, ok=False, interrupted=False, error=f"record not written: {exc}")
        if not result["interrupted"]:
            record_failure(point, args, result)
            failed.append(point)
            last = f"{result.get('attempts', 1)} attempt(s), last exit {result.get('returncode')}"
            bar.write(f"failed: {point.label()} ({last}); log: {result.get('log') or '-'}")

    main_thread = threading.current_thread() is threading.main_thread()  # SIGTERM, SIGHUP: as Ctrl-C unless nohup'd
    signals = [s for s in (signal.SIGTERM, signal.SIGHUP) if main_thread and signal.getsignal(s) != signal.SIG_IGN]
    previous = {sig: signal.signal(sig, signal.default_int_handler) for sig in signals}
    interrupted = False
    in_flight = {}
    try:
        for p in todo:  # every run submitted at once, in grid order; Ray starts each when its CPUs are free
            in_flight[task.remote(dict(job, name=p.name, argv=p.argv + runtime_flags(args)))] = p
        bar.set_postfix_str(f"done {finished}, failed 0, remaining {len(in_flight)}")
        for ref in ray.util.as_completed(list(in_flight), chunk_size=1, yield_obj_refs=True, timeout=1.0):
            finish(in_flight[ref], task_outcome(ray, ref, args.retries))
            del in_flight[ref]  # only once its record is written: an interrupt meanwhile still finds it
            bar.set_postfix_str(f"done {finished + done}, failed {len(failed)}, remaining {len(in_flight)}")
    except BaseException as exc:  # Ctrl-C, or a bug here: stop the runs rather than leave them running unwatched
        interrupted = isinstance(exc, KeyboardInterrupt)
        bar.write("interrupted: stopping the running runs (they resume from their last checkpoint next time)...")
        for ref in in_flight:
            ray.cancel(ref)  # KeyboardInterrupt inside the task: it stops its child, then ends
        for ref in ray.wait(list(in_flight), num_returns=len(in_flight), timeout=60.0)[0] if in_flight else []:
            if (result := task_outcome(ray, ref, args.retries))["ok"]:  # finished before the stop reached it: kept
                finish(in_flight[ref], result)
        if not interrupted:
            raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        bar.close()
        if started_here:
            ray.shutdown()
    where = os.path.join(args.results_dir, experiment)
    print(
        f"{experiment}: {done} run(s) finished in this sitting"
        + f", {len(failed)} failed {args.retries + 1} time(s)" * bool(failed)
        + f"; {finished + done}/{len(points)} recorded in {where}/"
    )
    for p in failed:
        print(f"  failed: {p.label()}: see {where}/failures.jsonl and {os.path.join(args.runs_dir, p.name)}.log")
    if interrupted:
        print("run the same command again to continue the grid")
    if interrupted or failed:
        return 130 if interrupted else 1
    print(f"next: python analysis/grid_tables.py report {experiment} --results-dir {shlex.quote(args.results_dir)}")
    return 0


def main(argv=None) -> int:
    args = parse_cli(Cli, argv)
    args.results_dir = real_path(args.results_dir)  # folder flags: from the current folder, as ppo_stabilize's
    args.runs_dir = real_path(args.runs_dir) if args.address is None else args.runs_dir  # a cluster: on its nodes
    try:
        return run_grid(EXPERIMENT_OF[type(args)], args)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
