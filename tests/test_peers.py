"""The peer scripts of benchmarks/peers/ (docs/peers.md): a toy-size training run of each (records present, with
their keys, under runs/ of the working folder by default), and bad input (one line, exit 2, nothing written).
Skipped where the peer library is not installed (requirements-peers.txt is optional)."""

import json
import os
import subprocess
import sys

import pytest

from benchmarks.peers import common

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PEERS = {  # name: (module that must import, script, default records folder under runs/peers/)
    "rsl_rl": ("rsl_rl", "benchmarks/peers/rsl_rl_ppo.py", "rsl_rl"),
    "sb3": ("stable_baselines3", "benchmarks/peers/sb3_ppo.py", "sb3"),
}
# toy size: cartpole, 2 iterations of 8 envs x 16 steps, an evaluation after each on 4 starts, one thread each
TOY = ["--task", "cartpole", "--iterations", "2", "--num-envs", "8", "--num-steps", "16", "--checkpoint-interval", "1"]
TOY += ["--eval-bank-size", "4", "--hidden", "8", "--torch-threads", "1", "--sim-threads", "1"]
EVAL_KEYS = {"iteration", "env_steps", "success_rate", "dwell", "occupancy", "wall_s"}
SUMMARY_KEYS = {"paper_cadence_best", "last10_median", "final", "paper_cadence_best_test", "final_test"}
SUMMARY_KEYS |= {"steps_per_second", "library", "library_version", "provenance", "rule_met", "env_steps"}


def run_peer(name: str, argv: list, cwd: str) -> subprocess.CompletedProcess:
    module, script, _ = PEERS[name]
    pytest.importorskip(module)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, os.path.join(ROOT, script), *argv]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=240, env=env)


def test_cadence_is_ppo_stabilize():
    """Evaluations at iteration 0, every checkpoint_interval and the last (ppo_stabilize.train), in stretches."""
    assert common.eval_iterations(200, 10) == [*range(0, 200, 10), 199]
    assert common.eval_iterations(2, 1) == [0, 1]
    assert common.chunks(21, 10) == [(0, 0), (1, 10), (11, 20)]
    assert common.cpu_preset("cartpole")["iterations"] == 200 and common.cpu_preset("humanoid")["hidden"] == (128, 128)


@pytest.mark.parametrize("name", sorted(PEERS))
def test_toy_run_writes_records(name, tmp_path):
    done = run_peer(name, TOY, str(tmp_path))
    assert done.returncode == 0, done.stderr[-3000:]
    run_dir = tmp_path / "runs" / "peers" / PEERS[name][2] / "cartpole__beta0__capnone__full__s0"  # the default
    assert sorted(p.name for p in tmp_path.iterdir()) == ["runs"]  # nothing outside runs/
    rows = [json.loads(line) for line in (run_dir / "eval.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [0, 1] and [r["env_steps"] for r in rows] == [128, 256]
    assert all(EVAL_KEYS <= set(r) and 0 <= r["success_rate"] <= 1 for r in rows)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary), SUMMARY_KEYS - set(summary)
    assert summary["final"]["iteration"] == 1 and summary["final_test"]["iteration"] == 1
    assert {"success_rate", "dwell", "occupancy"} <= set(summary["paper_cadence_best_test"])
    assert summary["steps_per_second"] > 0 and summary["library_version"]
    assert {"commit", "command", "numerics"} <= set(summary["provenance"])


@pytest.mark.parametrize("name", sorted(PEERS))
@pytest.mark.parametrize(
    "argv, words",
    [(["--iterations", "0"], "--iterations"), (["--task", "nope"], "--task")],
)
def test_bad_input_is_one_line(name, argv, words, tmp_path):
    done = run_peer(name, [*argv, "--out-dir", str(tmp_path / "out")], str(tmp_path))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], done.stderr
    assert done.stdout == "" and not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


def test_speed_benchmark_records_each_implementation_and_refuses_bad_input(tmp_path):
    pytest.importorskip("rsl_rl")
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "speed"
    argv = ["--iterations", "2", "--num-envs", "8", "--num-steps", "16", "--eval-bank-size", "4", "--out-dir", str(out)]
    done = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "peers", "speed.py"), *argv],
                          capture_output=True, text=True, timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "speed.json").read_text())
    assert set(record["median_steps_per_second"]) == {"ppo_stabilize", "rsl_rl", "sb3"}
    assert record["batch"] == 8 * 16 and record["ratio_to_ppo_stabilize"]["ppo_stabilize"] == 1.0
    assert all(len(v) == 1 and v[0] > 0 for v in record["steps_per_second"].values())  # iteration 1 of 0-1
    bad = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "peers", "speed.py"), "--iterations", "1"],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.strip() == "error: --iterations 1: needs 2 or more (the first warms up)"
