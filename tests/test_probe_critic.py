"""probe_critic.py: the probe's return targets against an independent GAE, the probe as an exact extra training
iteration, the surface grid, the checkpoint left untouched, Table 2 selection, CLI smoke and errors."""

import csv
import hashlib
import json
import os

import numpy as np
import pytest
from tiny import tiny_run_flags

import ppo_stabilize as ps
import probe_critic as pc

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

TINY = tiny_run_flags(num_envs=6, num_steps=12, iterations=3)


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    for flags in (["--beta", "0"], ["--beta", "1"], ["--beta", "1", "--velocity-cap", "4"]):
        assert ps.main(["--task", "pendubot", "--seed", "42", "--runs-dir", str(runs), *flags, *TINY]) == 0
    return str(runs)


def run_folder(runs, beta, cap):
    for name in sorted(os.listdir(runs)):
        cfg = json.load(open(os.path.join(runs, name, "config.json")))
        if cfg["beta"] == beta and cfg["velocity_cap"] == cap:
            return os.path.join(runs, name)


def plain_gae(rewards, values, dones, last_values, gamma, lam):
    T, N = rewards.shape
    returns = np.zeros((T, N))
    for n in range(N):
        advantage = 0.0
        for t in reversed(range(T)):
            next_value = last_values[n] if t == T - 1 else values[t + 1, n]
            not_done = 1.0 - dones[t, n]
            delta = rewards[t, n] + gamma * next_value * not_done - values[t, n]
            advantage = delta + gamma * lam * not_done * advantage
            returns[t, n] = advantage + values[t, n]
    return returns


def test_probe_return_targets_match_an_independent_gae(tiny_runs):
    run = run_folder(tiny_runs, 1.0, None)
    cfg, paths, _ = pc.load_run(run)
    record, details = pc.probe_checkpoint(paths[0], cfg)
    buf = details["buf"]
    values, rewards, dones = (buf[k].numpy().astype(np.float64) for k in ("values", "rewards", "dones"))
    returns = details["returns"].numpy()
    expected = plain_gae(
        rewards, values, dones, details["last_values"].numpy().astype(np.float64), cfg["gamma"], cfg["gae_lambda"]
    )
    np.testing.assert_allclose(returns, expected, rtol=1e-5, atol=1e-4)
    assert record["mean_return_target"] == pytest.approx(float(returns.mean()))
    minima = pc.trajectory_minima(returns, dones)
    assert len(minima) >= returns.shape[1]
    assert record["mean_abs_min_return_target"] == pytest.approx(float(np.abs(minima).mean()))


def test_trajectory_minima_split_at_episode_ends():
    returns = np.array([[3.0, 1.0], [-2.0, 5.0], [4.0, -7.0], [1.0, 2.0]])
    dones = np.array([[0, 0], [1, 0], [0, 0], [0, 1]], dtype=float)
    # env 0: pieces [3, -2] and [4, 1]; env 1: one piece [1, 5, -7, 2]
    assert sorted(pc.trajectory_minima(returns, dones).tolist()) == [-7.0, -2.0, 1.0]


def test_probe_is_the_runs_next_iteration_and_leaves_the_checkpoint_untouched(tiny_runs):
    run = run_folder(tiny_runs, 0.0, None)
    cfg, paths, _ = pc.load_run(run)
    with open(paths[0], "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    record, _ = pc.probe_checkpoint(paths[0], cfg)  # model_0: the probe replays iteration 1
    with open(os.path.join(run, "metrics.csv")) as f:
        logged = {int(r["iteration"]): r for r in csv.DictReader(f)}
    assert record["value_loss"] == pytest.approx(float(logged[1]["value_loss"]), rel=1e-6)
    assert record["kl"] == pytest.approx(float(logged[1]["kl"]), rel=1e-6)
    with open(paths[0], "rb") as f:
        assert hashlib.sha256(f.read()).hexdigest() == digest


class KnownCritic:
    """A stand-in agent whose value is a known function of the observation."""

    def value(self, obs):  # pendubot observation: cos th1, cos th2, sin th1, sin th2, th1', th2'
        return obs[:, 2] + 10 * obs[:, 3] + 100 * obs[:, 4]


def test_surface_evaluates_the_critic_at_the_grid_states():
    cfg = ps.resolve_config(ps.Args(task="pendubot"))
    values, x, y, labels, target = pc.critic_surface(KnownCritic(), cfg, 7)
    assert values.shape == (7, 7) and target == (0, 0)
    expected = np.sin(x)[None, :] + 10 * np.sin(y)[:, None]  # rows: theta2, columns: theta1, speeds 0
    np.testing.assert_allclose(values, expected, atol=1e-5)
    cfg = ps.resolve_config(ps.Args(task="franka"))
    states, x, y, _, target = pc.surface_slice(cfg, 5)
    assert states.qpos.shape == (25, 7) and np.all(states.qvel == 0)
    np.testing.assert_allclose(states.qpos[:, [0, 2, 4, 5, 6]], np.tile(ps.PANDA_DEFAULT[[0, 2, 4, 5, 6]], (25, 1)))
    assert target == (ps.PANDA_DEFAULT[1], ps.PANDA_DEFAULT[3])


def test_cli_table2_smoke_and_errors(tiny_runs, tmp_path, capsys):
    out = str(tmp_path / "probe")
    argv = ["--table2", "--runs-dir", tiny_runs, "--checkpoints", "2", "--grid", "5", "--out-dir", out]
    assert pc.main(argv) == 2  # the Franka runs are missing
    assert "Table 2 runs missing" in capsys.readouterr().err and not os.path.exists(out)
    assert pc.main(argv + ["--allow-missing"]) == 0
    with open(os.path.join(out, "table2.csv")) as f:
        rows = list(csv.DictReader(f))
    assert [r["run"] for r in rows] == ["pendubot beta=0 raw", "pendubot beta=1 raw", "pendubot beta=1 capped c=4"]
    assert all(r["checkpoints"] == "2" for r in rows)
    assert os.path.exists(os.path.join(out, "critic_surfaces.png")) and os.path.exists(os.path.join(out, "table2.md"))
    capsys.readouterr()
    assert pc.main(["--runs", str(tmp_path / "nothing"), "--out-dir", str(tmp_path / "other")]) == 2
    assert "no config.json" in capsys.readouterr().err
    assert pc.main(["--out-dir", out]) == 2  # neither --runs nor --table2


def test_checkpoint_of_another_task_is_refused(tiny_runs, tmp_path):
    run = run_folder(tiny_runs, 0.0, None)
    cfg, paths, _ = pc.load_run(run)
    other = dict(cfg, task="acrobot")
    with pytest.raises(pc.ConfigError, match="checkpoint of task pendubot"):
        pc.probe_checkpoint(paths[0], other)
    blind = dict(cfg, obs="no-velocity")
    with pytest.raises(pc.ConfigError, match="observation size 6"):
        pc.probe_checkpoint(paths[0], blind)


def test_cli_experiment_selects_the_sweeps_recorded_runs(tiny_runs, tmp_path, capsys):
    results = tmp_path / "results"
    name = os.path.basename(run_folder(tiny_runs, 1.0, 4.0))
    os.makedirs(results / "cap" / name)
    with open(results / "cap" / name / "summary.json", "w") as f:
        f.write("{}")
    out = str(tmp_path / "probe")
    argv = [
        "--experiment",
        "cap",
        "--results-dir",
        str(results),
        "--runs-dir",
        tiny_runs,
        "--checkpoints",
        "1",
        "--grid",
        "4",
        "--out-dir",
        out,
    ]
    assert pc.main(argv) == 0
    with open(os.path.join(out, "table2.csv")) as f:
        assert [r["run"] for r in csv.DictReader(f)] == ["pendubot beta=1 capped c=4"]
    capsys.readouterr()
    assert pc.main(["--experiment", "beta", "--results-dir", str(results), "--runs-dir", tiny_runs]) == 2
    assert "no records" in capsys.readouterr().err


def test_unusable_out_dir_and_an_indivisible_probe_batch_are_refused(tiny_runs, tmp_path, capsys):
    run = run_folder(tiny_runs, 0.0, None)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for out, needle in (
        (blocker, f"--out-dir {blocker}: it exists and is not a directory"),
        (blocker / "probe", f"--out-dir {blocker / 'probe'}: {blocker} is not a directory"),
    ):
        assert pc.main(["--runs", run, "--out-dir", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
    # a probe is one PPO update of the run's minibatches: 5 envs x 12 steps = 60 does not split into 8
    fake = tmp_path / "fake_run"
    (fake / "checkpoints").mkdir(parents=True)
    (fake / "checkpoints" / "model_0.pt").write_bytes(b"")  # refused before any checkpoint is read
    cfg = json.load(open(os.path.join(run, "config.json")))
    with open(fake / "config.json", "w") as f:
        json.dump(dict(cfg, minibatches=8), f)
    out = tmp_path / "probe"
    assert pc.main(["--runs", str(fake), "--num-envs", "5", "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "--num-envs 5: 5 envs x 12 steps = 60 is not divisible by the 8 minibatches of" in err, err
    assert sorted(os.listdir(tmp_path)) == ["a_file", "fake_run"]


def digests(folder):
    return {n: hashlib.sha256(open(os.path.join(folder, n), "rb").read()).hexdigest() for n in os.listdir(folder)}


def test_records_of_other_or_unrecorded_settings_are_never_overwritten(tiny_runs, tmp_path, capsys):
    import shutil

    committed = tmp_path / "committed"  # the committed Table 2 folder: records without a settings.json
    shutil.copytree(os.path.join(ROOT, "results", "probe"), committed)
    before = digests(committed)
    argv = ["--table2", "--runs-dir", tiny_runs, "--checkpoints", "2", "--grid", "5", "--allow-missing"]
    assert pc.main([*argv, "--out-dir", str(committed)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "made with settings it does not record" in err[0] and digests(committed) == before
    out = tmp_path / "probe"
    assert pc.main([*argv, "--out-dir", str(out)]) == 0
    assert json.load(open(out / "settings.json"))["checkpoints"] == 2
    made = digests(out)
    assert pc.main([*argv[:-3], "--checkpoints", "1", "--grid", "5", "--allow-missing", "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "checkpoints: 2 -> 1" in err[0] and digests(out) == made
    assert pc.main([*argv, "--out-dir", str(out)]) == 0  # the same settings: written again
