"""Tests of sweep.py and analysis/grid_tables.py report: grid expansion (counts, names, seeds), bad input, the moving
average and population std against hand values, records, skip-finished and Ray's retries with a stand-in run that
fails once or always, Ctrl-C, the report, and a two-run grid end to end at tiny scale, on a private Ray instance of
its own and on this module's Ray instance (started once)."""

import dataclasses
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

import ppo_stabilize as ps
import sweep
from analysis import grid_tables

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def ctrl_c_on():
    # a test run in the background of a non-interactive shell has SIGINT ignored, and children inherit that: the
    # Ctrl-C tests need it back
    signal.signal(signal.SIGINT, signal.SIG_DFL)


TINY = ["--iterations", "1", "--num-envs", "4", "--num-steps", "8", "--eval-bank-size", "4"]
# A stand-in for ppo_stabilize.py (sweep.py --script): the real script, except that seed 1 crashes once (mode
# "once"), always ("always"), or sleeps until interrupted after writing its pid ("sleep"); "timed": every seed writes
# when it started and ended; "plain": none of these.
# The mode is read from a file beside the script (a Ray worker does not see the driver's environment).
STAND_IN = r"""
import os, sys, time
import tyro
import ppo_stabilize as ps
args = tyro.cli(ps.Args, args=sys.argv[1:])
name = ps.default_run_name(ps.resolve_config(args))
mode = open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "mode")).read()
marker = os.path.join(args.runs_dir, name + ".crashed")
if args.seed == 1 and mode == "sleep":
    with open(os.path.join(args.runs_dir, "sleeper.pid"), "w") as f:
        f.write(str(os.getpid()))
    time.sleep(300)
if mode == "timed":  # when this run started and ended, for the test of --jobs
    start = time.time()
    code = ps.main(sys.argv[1:])
    with open(os.path.join(args.runs_dir, name + ".span"), "w") as f:
        f.write(f"{start} {time.time()}")
    sys.exit(code)
if args.seed == 1 and (mode == "always" or (mode == "once" and not os.path.exists(marker))):
    open(marker, "a").close()
    print("stand-in: crashing on purpose", file=sys.stderr)
    sys.exit(3)
sys.exit(ps.main(sys.argv[1:]))
"""


def dirs(tmp_path):
    return ["--runs-dir", str(tmp_path / "runs"), "--results-dir", str(tmp_path / "results")]


def stand_in(tmp_path, mode: str) -> str:
    path = tmp_path / "stand_in.py"
    path.write_text(STAND_IN)
    (tmp_path / "mode").write_text(mode)
    return str(path)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_address():
    """One Ray instance for the tests of this module that run grids (a start costs seconds): sweep.py's own private
    local instance, 2 CPUs, which sweep.main in this process uses as it is and a sweep.py process joins by address."""
    ray = pytest.importorskip("ray")
    sweep.start_local_ray(ray, num_cpus=2)
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


# --- grid expansion ---
def test_beta_grid_counts_names_and_seed_major_order(tmp_path):
    points = sweep.expand_grid("beta", sweep.Beta())
    tasks = list(ps.TASKS)
    assert sweep.BETAS == (0.0, 0.01, 0.1, 1.0, 10.0)
    assert len(points) == len(tasks) * 5 * 5 and len({p.name for p in points}) == len(points)
    assert [p.seed for p in points[:: len(tasks) * 5]] == [0, 1, 2, 3, 42]  # seed-major: whole figures per seed
    assert {(p.task, p.beta, p.seed) for p in points} == {
        (t, b, s) for t in tasks for b in sweep.BETAS for s in (0, 1, 2, 3, 42)
    }
    for p in points:
        assert p.cfg == ps.resolve_config(ps.Args(task=p.task, beta=p.beta, seed=p.seed))
        assert p.name == ps.default_run_name(p.cfg) and p.cfg["obs"] == "full" and p.cfg["velocity_cap"] is None
    # the README's plain command `ppo_stabilize.py --task cartpole --seed 0` is this grid's (cartpole, 0, 0) point:
    # the runs made before sweep.py (runs/, results/planar_beta0/) count as finished
    p = next(p for p in points if (p.task, p.beta, p.seed) == ("cartpole", 0.0, 0))
    assert p.name == "cartpole__beta0__capnone__full__cpu__s0__f7f8c551"
    assert sweep.finished_files(p, sweep.Beta(runs_dir=str(tmp_path), results_dir=str(tmp_path)))[0] is None


def test_grid_flags_and_other_grids(tmp_path, capsys):
    args = sweep.Beta(tasks=("pendubot",), betas=(0.0, 1.0), seeds=(3, 42), preset="paper", iterations=7, num_envs=16)
    points = sweep.expand_grid("beta", args)
    assert [(p.seed, p.beta) for p in points] == [(3, 0.0), (3, 1.0), (42, 0.0), (42, 1.0)]
    assert all(
        p.cfg["preset"] == "paper"
        and p.cfg["iterations"] == 7
        and p.cfg["num_envs"] == 16
        and p.cfg["hidden"] == [256, 256, 256]
        and "__paper__" in p.name
        for p in points
    )
    # runtime flags do not enter the config: the same run on any machine, thread count or device
    assert "--sim-threads" not in points[0].argv and "--threads-per-run" not in points[0].argv

    nv = sweep.expand_grid("no-velocity", sweep.NoVelocity(seeds=(0, 1, 2)))
    assert len(nv) == len(ps.TASKS) * 2 * 3 and {p.beta for p in nv} == {0.0}
    assert {(p.condition, p.cfg["obs"]) for p in nv} == {("full", "full"), ("no-velocity", "no-velocity")}
    beta0 = {p.name for p in sweep.expand_grid("beta", sweep.Beta(betas=(0.0,), seeds=(0, 1, 2)))}
    assert {p.name for p in nv if p.condition == "full"} == beta0  # shared runs: trained once

    capsys.readouterr()
    cap = sweep.expand_grid("cap", sweep.Cap())
    assert "left out" not in capsys.readouterr().out  # both of Fig. 4's tasks exist
    # beta = 0 capped is the raw run (r0 - 0 * min(e_v, c) = r0): 5 raw + 4 capped betas per task and seed
    assert {(p.task, p.condition, p.beta) for p in cap} == {
        (t, v, b)
        for t in ("pendubot", "franka")
        for v in ("raw", "capped")
        for b in sweep.BETAS
        if (v, b) != ("capped", 0.0)
    }
    assert len(cap) == 2 * 5 * (5 + 4)
    assert all(p.cfg["velocity_cap"] == (4.0 if p.condition == "capped" else None) for p in cap)


def test_completeness_grid_is_franka_full_and_partial_with_1e_3():
    points = sweep.expand_grid("completeness", sweep.Completeness())
    assert sweep.COMPLETENESS_BETAS == (0.0, 1e-3, 0.01, 0.1, 1.0)
    assert {(p.task, p.condition, p.cfg["franka_target"], p.beta, p.seed) for p in points} == {
        ("franka", v, v.lower(), b, s)
        for v in ("Full", "Partial")
        for b in sweep.COMPLETENESS_BETAS
        for s in (0, 1, 2, 3, 42)
    }
    assert len(points) == 2 * 5 * 5
    assert all(p.name.startswith(f"franka_{p.cfg['franka_target']}__beta") for p in points)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (
            ["beta", "--tasks", "cartpole", "nope"],
            "invalid choice 'nope' for argument '--tasks'. Expected one of: acrobot, cartpole, double_cartpole, "
            "franka, humanoid, pendubot, quadcopter.",
        ),
        (
            ["beta", "--preset", "huge"],
            "invalid choice 'huge' for argument '--preset'. Expected one of: cpu, cpu-long, paper",
        ),
        (["beta", "--seeds", "1", "1"], "distinct seeds"),
        (["beta", "--betas", "-1"], "--beta must be a finite number >= 0"),
        (["beta", "--address", "127.0.0.1:6379", "--jobs", "2"], "--jobs sizes the private Ray instance"),
        (["beta", "--threads-per-run", "0"], "--threads-per-run must be >= 1"),
        (["beta", "--script", "missing.py"], "--script missing.py: no such file"),
        (
            ["report", "nope"],
            "invalid choice 'nope' for argument 'experiment'. Expected one of: beta, cap, completeness, no-velocity",
        ),
        (["report", "beta", "--preset", "huge"], "invalid choice 'huge' for argument '--preset'"),
        (["report", "beta", "--smooth", "50"], "--smooth must be an odd number"),
    ],
)
def test_bad_input_one_line_error_nothing_written(argv, needle, tmp_path, capsys):
    report = argv[0] == "report"
    extra = ["--results-dir", str(tmp_path / "results")] if report else dirs(tmp_path)
    try:
        code = (grid_tables if report else sweep).main(argv + extra)
    except SystemExit as exc:  # a choice refused by the CLI parser (Literal types) exits from parse_cli
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not os.listdir(tmp_path)


def test_unusable_output_folders_and_batches_are_refused(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    grid = ["beta", "--tasks", "cartpole", "--betas", "0", "--seeds", "0", *TINY, "--no-progress"]
    results, runs = str(tmp_path / "results"), str(tmp_path / "runs")
    for argv, needle in (
        (
            [*grid, "--results-dir", str(blocker), "--runs-dir", runs],
            f"--results-dir {blocker}: it exists and is not a directory",
        ),
        (
            [*grid, "--results-dir", results, "--runs-dir", str(blocker / "runs")],
            f"--runs-dir {blocker / 'runs'}: {blocker} is not a directory, so the folder cannot be created",
        ),
        (
            [
                "beta",
                "--tasks",
                "cartpole",
                "--betas",
                "0",
                "--seeds",
                "0",
                "--num-envs",
                "3",
                "--num-steps",
                "5",
                "--results-dir",
                results,
                "--runs-dir",
                runs,
            ],
            "num_envs * num_steps = 15 is not divisible by --minibatches 4",
        ),
    ):
        assert sweep.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
    # report: the figures go beside the records, which must be writable (os.access stands in: tests run as root)
    record = tmp_path / "results" / "beta" / "x"
    record.mkdir(parents=True)
    real_access = os.access
    monkeypatch.setattr(
        os,
        "access",
        lambda p, mode: False if str(p).endswith(os.path.join("results", "beta")) else real_access(p, mode),
    )
    monkeypatch.setattr(grid_tables, "load_records", lambda experiment, args: [])
    assert grid_tables.main(["report", "beta", "--results-dir", results]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--results-dir {results}:" in err and "it is not writable" in err, err
    assert sorted(os.listdir(tmp_path)) == ["a_file", "results"] and os.listdir(record) == []


def test_unknown_experiment_subcommand_is_refused(capsys):
    for argv in (["figure9"], ["report", "beta"], ["collect"]):  # report and collect: analysis/grid_tables.py
        with pytest.raises(SystemExit) as exc:
            sweep.main(argv)
        assert exc.value.code == 2


def test_unreachable_ray_address_fails_before_any_run(tmp_path, capsys):
    pytest.importorskip("ray")
    argv = [
        "beta",
        "--tasks",
        "cartpole",
        "--betas",
        "0",
        "--seeds",
        "0",
        "--address",
        f"127.0.0.1:{free_port()}",
        "--no-progress",
        *dirs(tmp_path),
    ]
    assert sweep.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no Ray cluster reachable" in err, err
    assert not os.listdir(tmp_path)


# --- App. C smoothing and the population std of the figures, against hand values ---
def test_moving_average_hand_values():
    np.testing.assert_allclose(grid_tables.moving_average([1, 2, 3, 4, 5], 3), [1.5, 2, 3, 4, 4.5])
    np.testing.assert_allclose(
        grid_tables.moving_average([1, 2, 3, 4, 5], 5), [2, 2.5, 3, 3.5, 4]
    )  # windows cut at ends
    np.testing.assert_allclose(grid_tables.moving_average([1, 2, 3], 1), [1, 2, 3])
    np.testing.assert_allclose(grid_tables.moving_average([1, np.nan, 3, np.nan], 3), [1, 2, 3, 3])  # NaNs left out
    assert np.isnan(grid_tables.moving_average([np.nan, np.nan], 3)).all()
    x = np.arange(100.0)
    y = grid_tables.moving_average(x, 51)  # the paper's window
    np.testing.assert_allclose(y[25:75], x[25:75])  # a centred window leaves a ramp unchanged inside
    assert y[0] == pytest.approx(12.5) and y[99] == pytest.approx(np.mean(x[74:]))


def test_population_std_hand_values():
    assert grid_tables.mean_std([2, 4, 4, 4, 5, 5, 7, 9]) == (5.0, 2.0)  # ddof = 0
    m, s = grid_tables.mean_std([1, 2, 3, 4])
    assert m == 2.5 and s == pytest.approx(math.sqrt(1.25))
    assert grid_tables.mean_std([3.0]) == (3.0, 0.0)
    mean, std, count = grid_tables.seed_mean_std([np.array([1.0, 2.0, 3.0]), np.array([3.0, 4.0])])
    np.testing.assert_allclose(mean, [2, 3, 3])
    np.testing.assert_allclose(std, [1, 1, 0])
    np.testing.assert_array_equal(count, [2, 2, 1])


def test_a_statistic_some_seeds_lack_names_the_seeds_it_covers():
    nan = float("nan")
    assert grid_tables.seeds_mean_pm_std([1.0, 3.0], "0 1") == "2.00 ± 1.00"
    assert grid_tables.seeds_mean_pm_std([nan, 2.0, 4.0], "0 1 2") == "3.00 ± 1.00 (seeds 1 2)"
    assert grid_tables.seeds_mean_pm_std([nan, 19.17], "0 1") == "19.17 (seed 1)"  # not "19.17 ± 0.00"
    assert grid_tables.seeds_mean_pm_std([nan, nan], "0 1") == "-"


def test_curves_csv_joins_training_and_evaluation():
    metrics = (
        "iteration,env_steps,wall_s,sps,mean_return,value_loss,mean_r0,mean_e_v,policy_loss\n"
        "0,10,0.5,20,-12.3456789,4908.2066,-4.1,8.0,0.1\n1,20,1.0,20,nan,4407.277832,-4.0,9.0,0.2\n"
    )
    evals = '{"success_rate": 0.25, "dwell": 0.5, "iteration": 1, "env_steps": 20, "wall_s": 1.0}\n'
    lines = sweep.curves_csv(metrics, evals).splitlines()
    assert lines[0] == "iteration,env_steps,wall_s,mean_return,value_loss,mean_r0,mean_e_v,eval_success_rate,eval_dwell"
    assert lines[1] == "0,10,0.5,-12.3457,4908.21,-4.1,8,,"
    assert lines[2] == "1,20,1,nan,4407.28,-4,9,0.25,0.5"


# --- end to end on Ray: a run made by hand is recorded, one crashes once and Ray retries it, a rerun skips all ---
def test_sweep_uses_only_rays_public_api():
    # Ray schedules the runs (every run submitted, each asking for --threads-per-run CPUs): no queue of sweep's own
    # around ray.wait, and no private Ray module or constant
    source = open(os.path.join(ROOT, "sweep.py")).read()
    assert "_private" not in source and "ray.wait(list(in_flight), num_returns=1" not in source
    assert "ray.util.as_completed" in source


def test_grid_records_retries_skips_and_reports(ray_address, tmp_path, capsys):
    runs = tmp_path / "runs"
    # seed 2 was run by hand with the plain command (as the 12 runs of results/planar_beta0): finished already
    plain = subprocess.run(
        [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), "--task", "cartpole", "--seed", "2", *TINY]
        + ["--runs-dir", str(runs), "--sim-threads", "1", "--torch-threads", "1", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert plain.returncode == 0, plain.stderr
    argv = ["beta", "--tasks", "cartpole", "--betas", "0", "--seeds", "0", "1", "2", *TINY, "--jobs", "1"]
    argv += ["--retries", "1", "--no-progress", "--script", stand_in(tmp_path, "once"), *dirs(tmp_path)]
    assert sweep.main(argv) == 0
    out = capsys.readouterr().out
    assert "1 finished, 2 to run (1 finished in" in out and "2 run(s) finished in this sitting" in out
    assert "failed:" not in out and "next: python analysis/grid_tables.py report beta" in out
    points = sweep.expand_grid(
        "beta",
        sweep.Beta(
            tasks=("cartpole",), betas=(0.0,), seeds=(0, 1, 2), iterations=1, num_envs=4, num_steps=8, eval_bank_size=4
        ),
    )
    results = tmp_path / "results" / "beta"
    for p in points:
        rec = results / p.name
        assert json.loads((rec / "config.json").read_text()) == p.cfg
        summary = json.loads((rec / "summary.json").read_text())
        assert summary == json.loads((runs / p.name / "summary.json").read_text())
        header = (rec / "curves.csv").read_text().splitlines()[0].split(",")
        for column in ("iteration", "mean_return", "value_loss", "mean_r0", "mean_e_v", "eval_dwell"):
            assert column in header
        assert "eval_success_rate" in header
    assert not (runs / f"{points[2].name}.log").exists()  # seed 2: recorded, not run again
    # seed 1 crashed once and Ray ran it again: two attempts in its log, no failure record (it finished)
    log = (runs / f"{points[1].name}.log").read_text()
    assert log.count("=== sweep attempt") == 2 and "crashing on purpose" in log
    assert not (results / "failures.jsonl").exists()

    # the same command again: everything finished, nothing runs (the stand-in would crash seed 1 now)
    stand_in(tmp_path, "always")
    assert sweep.main(argv) == 0
    assert "3 finished, 0 to run" in capsys.readouterr().out
    assert (runs / f"{points[1].name}.log").read_text().count("=== sweep attempt") == 2

    # report: Fig. 2 CSV/PNG, table, App. C curves
    assert grid_tables.main(["report", "beta", "--results-dir", str(tmp_path / "results")]) == 0
    rows = (results / "fig2_beta.csv").read_text().splitlines()
    assert (
        len(rows) == 2
        and rows[0].startswith("task,condition,beta,")
        and rows[1].startswith("cartpole,full,0,3,0 1 2,1,32,")
    )
    for name in ("fig2_beta.png", "table.md", "appc_curves.csv", "appc_return.png", "appc_value_loss.png"):
        assert (results / name).stat().st_size > 0
    dwell = [json.loads((results / p.name / "summary.json").read_text())["best"]["dwell"] for p in points]
    row = dict(zip(rows[0].split(","), rows[1].split(",")))
    assert float(row["best_dwell_mean"]) == pytest.approx(np.mean(dwell), rel=1e-5)
    assert float(row["best_dwell_std"]) == pytest.approx(np.std(dwell), rel=1e-5, abs=1e-9)
    # --seeds keeps only the seeds named: the mean is seed 0's and 2's alone
    assert grid_tables.main(["report", "beta", "--seeds", "0", "2", "--results-dir", str(tmp_path / "results")]) == 0
    rows = (results / "fig2_beta.csv").read_text().splitlines()
    row = dict(zip(rows[0].split(","), rows[1].split(",")))
    assert row["seeds"] == "0 2" and row["n_seeds"] == "2"
    assert float(row["best_dwell_mean"]) == pytest.approx(np.mean([dwell[0], dwell[2]]), rel=1e-5)


def test_retries_are_bounded_and_the_others_go_on(ray_address, tmp_path, capsys):
    argv = ["beta", "--tasks", "cartpole", "--betas", "0", "--seeds", "1", "0", *TINY, "--jobs", "2", "--retries"]
    argv += ["1", "--no-progress", "--script", stand_in(tmp_path, "always"), *dirs(tmp_path)]
    assert sweep.main(argv) == 1
    out = capsys.readouterr().out
    assert "1 failed 2 time(s)" in out and "failed: cartpole full beta=0 seed=1 (2 attempt(s), last exit 3)" in out
    results = tmp_path / "results" / "beta"
    # one failure record, written once Ray's retries are spent: the last attempt's exit status and log tail
    failures = [json.loads(line) for line in (results / "failures.jsonl").read_text().splitlines()]
    assert [(f["seed"], f["condition"], f["attempts"], f["returncode"]) for f in failures] == [(1, "full", 2, 3)]
    assert "crashing on purpose" in failures[0]["error"] and failures[0]["log"].endswith(".log")
    assert (tmp_path / "runs" / f"{failures[0]['run']}.log").read_text().count("=== sweep attempt") == 2
    recorded = [d for d in os.listdir(results) if os.path.isdir(results / d)]
    assert len(recorded) == 1 and "__s0__" in recorded[0]  # seed 0 finished although seed 1 kept crashing


def wait_for_sleeper_and_record(tmp_path, proc, seed_tag="__s0__"):
    results, pid_file = tmp_path / "results" / "beta", tmp_path / "runs" / "sleeper.pid"
    deadline = time.time() + 180
    while (
        time.time() < deadline
        and proc.poll() is None
        and not (
            pid_file.exists()
            and results.exists()
            and any(seed_tag in d and ".tmp" not in d for d in os.listdir(results))
        )
    ):
        time.sleep(0.2)
    assert pid_file.exists() and results.exists(), proc.communicate(timeout=30)[0]
    return int(pid_file.read_text())


def test_ctrl_c_keeps_finished_records_and_stops_running_runs_then_a_cluster_finishes(ray_address, tmp_path):
    # first sitting, a private Ray instance of its own: seed 0 finishes, seed 1 hangs; Ctrl-C
    argv = [sys.executable, os.path.join(ROOT, "sweep.py"), "beta", "--tasks", "cartpole", "--betas", "0", "--seeds"]
    argv += ["0", "1", *TINY, "--no-progress", "--script", stand_in(tmp_path, "sleep"), *dirs(tmp_path)]
    proc = subprocess.Popen(
        argv + ["--jobs", "2"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=ctrl_c_on
    )
    results = tmp_path / "results" / "beta"
    sleeper = wait_for_sleeper_and_record(tmp_path, proc)
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 130, out
    assert "ray at " in out and "(private local instance)" in out
    assert "run the same command again" in out
    with pytest.raises(ProcessLookupError):
        os.kill(sleeper, 0)  # ray.cancel reached the task, and the task stopped its run (SIGINT)
    assert [d for d in os.listdir(results) if "__s0__" in d]  # the finished run's record is kept
    assert not (results / "failures.jsonl").exists()  # an interruption is not a failure
    # second sitting, the same grid as Ray tasks on a cluster (this module's instance): seed 0 is skipped, seed 1 runs
    stand_in(tmp_path, "plain")
    run = subprocess.run(argv + ["--address", ray_address], capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "1 finished, 1 to run" in run.stdout and f"ray at {ray_address}" in run.stdout
    assert "private local instance" not in run.stdout  # joined the cluster at --address
    names = sorted(d for d in os.listdir(results) if os.path.isdir(results / d))
    assert len(names) == 2 and "__s0__" in names[0] and "__s1__" in names[1]
    for name in names:
        assert json.loads((results / name / "summary.json").read_text())["iterations"] == 1
        assert (results / name / "curves.csv").exists() and (tmp_path / "runs" / f"{name}.log").exists()
    assert not (results / "failures.jsonl").exists()


def test_sigterm_stops_a_grid_and_an_ignored_sighup_stays_ignored(tmp_path):
    # nohup: SIGHUP ignored before the sweep starts stays ignored (the grid goes on); SIGTERM stops it as Ctrl-C does
    def nohup():
        signal.signal(signal.SIGHUP, signal.SIG_IGN)

    argv = [sys.executable, os.path.join(ROOT, "sweep.py"), "beta", "--tasks", "cartpole", "--betas", "0", "--seeds"]
    argv += ["0", "1", *TINY, "--jobs", "2", "--no-progress", "--script", stand_in(tmp_path, "sleep"), *dirs(tmp_path)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=nohup)
    sleeper = wait_for_sleeper_and_record(tmp_path, proc)
    proc.send_signal(signal.SIGHUP)
    time.sleep(3)
    assert proc.poll() is None
    os.kill(sleeper, 0)  # the run goes on
    proc.send_signal(signal.SIGTERM)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 130 and "run the same command again" in out, out


def test_folder_flags_are_taken_from_the_current_folder(tmp_path):
    done = subprocess.run(
        [sys.executable, os.path.join(ROOT, "sweep.py"), "beta", "--tasks", "cartpole", "--seeds", "0", "--betas", "0"]
        + ["--runs-dir", "here", "--dry-run", "--no-progress"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert f"--runs-dir {tmp_path / 'here'} " in done.stdout  # not the script's folder
    assert "0 finished, 1 to run" in done.stdout  # results/ of tmp_path: no records there
    assert not (tmp_path / "here").exists() and not (tmp_path / "results").exists()


def test_ctrl_c_checkpoints_a_real_run_and_the_same_grid_resumes_it(ray_address, tmp_path):
    # the real ppo_stabilize.py as the child: Ctrl-C of the sweep reaches it through ray.cancel, it checkpoints the
    # iteration it is in and exits; the same grid command then resumes that run from its checkpoint and finishes it
    flags = ["--iterations", "30", "--num-envs", "4", "--num-steps", "8", "--eval-bank-size", "4"]
    argv = [sys.executable, os.path.join(ROOT, "sweep.py"), "beta", "--tasks", "cartpole", "--betas", "0", "--seeds"]
    argv += ["0", *flags, "--checkpoint-interval", "5", "--no-progress", *dirs(tmp_path)]
    proc = subprocess.Popen(
        argv + ["--jobs", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=ctrl_c_on
    )
    runs, deadline = tmp_path / "runs", time.time() + 180
    metrics = lambda: [p for p in runs.glob("*/metrics.csv")]  # noqa: E731
    while (
        time.time() < deadline
        and proc.poll() is None
        and not (metrics() and len(metrics()[0].read_text().splitlines()) > 3)
    ):
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate(timeout=30)[0]
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=120)[0]
    assert proc.returncode == 130, out
    (run,) = [p.parent for p in metrics()]
    stopped_at = max(int(p.stem[len("model_") :]) for p in (run / "checkpoints").glob("model_*.pt"))
    assert stopped_at < 29 and not (run / "summary.json").exists(), out  # stopped inside the run, checkpointed
    assert not (tmp_path / "results" / "beta").exists() or not os.listdir(tmp_path / "results" / "beta")
    done = subprocess.run(argv + ["--address", ray_address], capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    log = (runs / f"{run.name}.log").read_text()
    assert "resuming" in log and f"from iteration {stopped_at}" in log
    rows = [line.split(",")[0] for line in (run / "metrics.csv").read_text().splitlines()[1:]]
    assert rows == [str(i) for i in range(30)]  # every iteration once: the ones before the stop kept, the rest added
    summary = json.loads((tmp_path / "results" / "beta" / run.name / "summary.json").read_text())
    assert summary["final"]["iteration"] == 29


def test_a_grid_with_a_budget_override_keeps_its_records_out_of_results(tmp_path):
    # records go beside the runs unless --results-dir is given (the committed grids: --results-dir results)
    assert sweep.Beta().results_dir == os.path.join("runs", "records")
    assert sweep.Beta(iterations=5).results_dir == os.path.join("runs", "records")
    assert sweep.Cap(num_envs=8, runs_dir=str(tmp_path)).results_dir == str(tmp_path / "records")
    assert sweep.Beta(iterations=5, results_dir="mine").results_dir == "mine"
    parsed = sweep.parse_cli(sweep.Cli, ["beta", "--eval-bank-size", "4"])
    assert parsed.results_dir == os.path.join("runs", "records")
    # --compile True is a trial too: compiled runs never land among the eager records, and their flag is in the argv
    compiled = sweep.parse_cli(sweep.Cli, ["beta", "--compile", "True", "--tasks", "cartpole", "--seeds", "0"])
    assert compiled.results_dir == os.path.join("runs", "records")
    (point,) = sweep.expand_grid("beta", dataclasses.replace(compiled, betas=(0.0,)))
    assert point.argv[-2:] == ["--compile", "True"] and point.cfg["compile"] is True


def test_jobs_bounds_the_runs_at_once_on_a_private_instance(tmp_path):
    # Ray schedules the runs (sweep has no queue of its own): a private instance with CPUs for --jobs 1 runs the
    # grid's two runs one after the other
    argv = [sys.executable, os.path.join(ROOT, "sweep.py"), "beta", "--tasks", "cartpole", "--betas", "0", "--seeds"]
    argv += ["0", "1", *TINY, "--jobs", "1", "--no-progress", "--script", stand_in(tmp_path, "timed"), *dirs(tmp_path)]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 CPUs" in done.stdout and "(private local instance)" in done.stdout
    spans = sorted(tuple(map(float, p.read_text().split())) for p in (tmp_path / "runs").glob("*.span"))
    assert len(spans) == 2 and spans[0][1] <= spans[1][0]  # the second started after the first had ended
