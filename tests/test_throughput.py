"""Smoke test of benchmarks/throughput.py (a broken benchmark fails it): the four figures and their ratios of one
tiny measurement, as the JSON line it appends to --out."""

import json
import math

import torch
import tyro

from benchmarks import throughput

TINY = ["--num-envs", "2", "--steps", "5", "--train-iterations", "2", "--train-num-steps", "8"]


def no_constant(name):
    """json.loads' parse_constant: NaN and Infinity are not JSON (a strict parser rejects them)."""
    raise ValueError(f"not strict JSON: {name}")


def check_record(rec: dict, task: str, repeats: int):
    assert rec["task"] == task and rec["repeats"] == repeats and rec["train_num_steps"] == 8
    for key in ("raw_long_sps", "raw_step_sps", "env_sps", "train_sps"):
        assert rec[key] > 0 and rec[key.replace("_sps", "_spread")] >= 0, key
    assert rec["env_over_raw_step"] == rec["env_sps"] / rec["raw_step_sps"]
    assert rec["train_over_env"] == rec["train_sps"] / rec["env_sps"]
    # the ceiling the update sets: one iteration's env steps (2 envs x 8) at env_sps, over those plus the update
    env_s = 2 * 8 / rec["env_sps"]
    assert rec["update_s"] > 0 and rec["update_spread"] >= 0
    assert abs(rec["train_over_env_bound"] - env_s / (env_s + rec["update_s"])) < 1e-12


def test_throughput_benchmark_smoke(tmp_path, capsys):
    out = tmp_path / "t.jsonl"
    throughput.main(
        tyro.cli(
            throughput.Args, args=["--task", "pendubot", *TINY, "--repeats", "2", "--threads", "1", "--out", str(out)]
        )
    )
    (rec,) = [json.loads(line, parse_constant=no_constant) for line in out.read_text().splitlines()]
    check_record(rec, "pendubot", repeats=2)
    assert rec["train_physics_us"] > 0 and rec["preset"] == "cpu" and rec["train_hidden"] == [64, 64]
    assert "env/raw_step" in capsys.readouterr().out


def test_physics_call_benchmark_smoke(tmp_path, capsys):
    # benchmarks/physics_call.py: both ways of the physics call, back to back and with a gap, as JSON lines
    from benchmarks import physics_call

    out = tmp_path / "p.jsonl"
    argv = ["--task", "pendubot", "--num-envs", "4", "--gaps-us", "0", "50", "--block", "3", "--blocks", "2"]
    physics_call.main(tyro.cli(physics_call.Args, args=[*argv, "--out", str(out)]))
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["gap_us"] for r in recs] == [0, 50]
    for r in recs:
        assert r["rollout_pool_us"] > 0 and r["physics_threads_us"] > 0
        assert r["threads_over_pool"] == r["physics_threads_us"] / r["rollout_pool_us"]
    assert "PhysicsThreads" in capsys.readouterr().out


def test_profile_update_benchmark_smoke(capsys):
    # benchmarks/profile_update.py: the timed updates and the profiler's table by operator
    from benchmarks import profile_update

    profile_update.main(tyro.cli(profile_update.Args, args=["--rows", "256", "--repeats", "1", "--threads", "1"]))
    out = capsys.readouterr().out
    # the table's rows are the top operators by self CPU time, which depend on the load: any aten operator will do
    assert "ppo_update, 256 rows, 1 threads:" in out and "Self CPU" in out and "aten::" in out


def test_profile_update_levers_smoke(capsys):
    # --levers: eager vs torch.compile'd update and the exp-based ELU, whose values and gradient are ELU's
    from benchmarks import profile_update

    profile_update.main(
        tyro.cli(profile_update.Args, args=["--rows", "256", "--repeats", "1", "--threads", "1", "--levers"])
    )
    out = capsys.readouterr().out
    assert "compiled / eager:" in out and "largest |torch elu - ExpELU|:" in out
    x = torch.linspace(-4, 4, 101, dtype=torch.float64, requires_grad=True)
    y = profile_update.ExpELU.apply(x)
    y.sum().backward()
    expected = torch.where(x > 0, x, torch.expm1(x))
    assert torch.allclose(y, expected, atol=1e-12)
    assert torch.allclose(x.grad, torch.where(x > 0, torch.ones_like(x), torch.exp(x)), atol=1e-12)


def test_records_are_strict_json_and_gpu_records_drop_cpu_only_figures():
    rec = dict(task="cartpole", train_sps=10.0, train_physics_us=math.nan, mj_step_us=1.5, spread=math.inf)
    line = throughput.strict_json(rec)
    assert json.loads(line, parse_constant=no_constant) == dict(rec, train_physics_us=None, spread=None)
    gpu = throughput.for_device(rec, "cuda:0")
    assert not set(throughput.CPU_ONLY) & set(gpu) and gpu["train_sps"] == 10.0
    assert throughput.for_device(rec, "cpu") == rec


def test_throughput_compile_measures_compiled_training_beside_eager(tmp_path, capsys):
    # --compile: a compiled training measurement interleaved with the eager one, and their ratios
    out = tmp_path / "t.jsonl"
    argv = ["--task", "cartpole", *TINY, "--repeats", "1", "--threads", "1", "--compile", "--out", str(out)]
    throughput.main(tyro.cli(throughput.Args, args=argv))
    (rec,) = [json.loads(line, parse_constant=no_constant) for line in out.read_text().splitlines()]
    check_record(rec, "cartpole", repeats=1)
    assert rec["compile"] is True and rec["train_compiled_sps"] > 0 and rec["update_compiled_s"] > 0
    assert rec["train_compiled_over_eager"] == rec["train_compiled_sps"] / rec["train_sps"]
    assert rec["update_compiled_over_eager"] == rec["update_compiled_s"] / rec["update_s"]
    assert "--compile: train_sps" in capsys.readouterr().out
