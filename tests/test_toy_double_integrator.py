"""Tests of toy_double_integrator.py: Appendix E's formulas against Monte Carlo, the plant, the "stabilized" definition
and the chain table's 90 % rule on synthetic inputs, evaluation against a closed form, a short PPO run, the CLI."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

import toy_double_integrator as toy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_cli(*args):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, "toy_double_integrator.py"), *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_optimal_policy_reaches_origin_in_two_steps_and_return_matches_j_star():
    gen = torch.Generator().manual_seed(0)
    x = toy.sample_initial(gen, 200000, 2, 1.5, 0.7)
    x0 = x.clone()
    ret = torch.zeros(len(x))
    gamma = 0.9
    for t in range(6):
        ret += gamma**t * -(x[:, 0] ** 2)
        x = toy.plant_step(x, toy.optimal_action(x[:, 0], x[:, 1]), 1e9)
        if t >= 1:
            assert x.abs().max() < 1e-5  # (q0, v0) -> (q0 + v0, -q0 - v0) -> (0, 0)
    np.testing.assert_allclose(
        ret.numpy(), -(x0[:, 0] ** 2 + gamma * (x0[:, 0] + x0[:, 1]) ** 2).numpy(), rtol=1e-5, atol=1e-6
    )
    assert ret.mean().item() == pytest.approx(toy.optimal_return(1.5, 0.7, gamma), rel=0.01)  # MC vs closed form


def test_q_only_optimum_and_irreducible_error_by_monte_carlo():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, 400000)
    v = rng.uniform(-0.8, 0.8, 400000)
    # independent v: E[v | q] = 0, Var(v | q) = nu^2 / 3
    mu_star = toy.q_only_optimal_mean(q, 0.0)
    np.testing.assert_allclose(mu_star, -q)
    err = np.mean((mu_star - toy.optimal_action(q, v)) ** 2)
    assert err == pytest.approx(toy.irreducible_error(0.8**2 / 3), rel=0.01)
    # mu_q* minimizes the local cost averaged over hidden v: shifting it by any c costs c^2 more
    for c in (-0.3, 0.2):
        assert np.mean((mu_star + c - toy.optimal_action(q, v)) ** 2) == pytest.approx(err + c**2, rel=0.01)


def test_local_advantage_has_zero_mean_and_gradient_two_times_a_star_minus_mu():
    gen = torch.Generator().manual_seed(1)
    q, v, mu, sigma = 0.4, -0.7, 0.3, 0.6
    a = mu + sigma * torch.randn(1_000_000, generator=gen, dtype=torch.float64)
    adv = toy.local_advantage(a, mu, sigma, toy.optimal_action(q, v))
    assert adv.mean().item() == pytest.approx(0.0, abs=0.01)  # A~ is an advantage: zero mean under pi
    grad = toy.ppo_mean_gradient_mc(q, v, mu, sigma, 1_000_000, gen)
    assert grad == pytest.approx(2 * (toy.optimal_action(q, v) - mu), abs=0.02)


def test_chain_plant_and_state_bound():
    x = torch.tensor([[1.0, 2.0, 3.0]])
    nxt = toy.plant_step(x, torch.tensor([0.5]), 100.0)
    assert nxt.tolist() == [[3.0, 5.0, 3.5]]
    assert toy.plant_step(torch.tensor([[9.0, 9.0]]), torch.tensor([9.0]), 10.0).tolist() == [[10.0, 10.0]]


def test_short_ppo_full_observation_beats_q_only():
    args = toy.Args(num_envs=256, iterations=40, horizon=24, eval_horizon=40, torch_threads=1)
    torch.set_num_threads(1)
    full = toy.train(args, 2, 2, 0)
    qonly = toy.train(args, 2, 1, 0)
    ef = toy.evaluate(args, toy.mean_policy(full), 2, 2)
    eq = toy.evaluate(args, toy.mean_policy(qonly), 2, 1)
    assert ef["final_abs_q"] < eq["final_abs_q"]
    assert ef["discounted_return"] > eq["discounted_return"]


def test_cli_smoke_pair_and_chain(tmp_path):
    out = run_cli(
        "--iterations",
        "2",
        "--num-envs",
        "64",
        "--eval-bank-size",
        "16",
        "--out-dir",
        str(tmp_path),
        "--torch-threads",
        "1",
    )
    assert out.returncode == 0, out.stderr
    res = json.loads((tmp_path / "double_integrator_s0.json").read_text())
    assert {"full", "q_only", "optimal", "gradient_check", "J_star_analytic"} <= set(res)
    assert (tmp_path / "double_integrator_s0.png").exists()
    assert any(os.scandir(tmp_path / "tb"))
    out = run_cli(
        "--mode",
        "chain",
        "--order",
        "3",
        "--obs-order",
        "2",
        "--iterations",
        "2",
        "--num-envs",
        "64",
        "--eval-bank-size",
        "16",
        "--out-dir",
        str(tmp_path),
        "--torch-threads",
        "1",
    )
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "chain_d3_k2_s0.json").read_text())["obs_order"] == 2


@pytest.mark.parametrize(
    "flags,needle",
    [
        (["--mode", "chain", "--order", "0"], "order d must be >= 1"),
        (["--mode", "chain", "--order", "2", "--obs-order", "3"], "--obs-order k must satisfy 1 <= k <= d = 2"),
        (["--theta", "0"], "--theta must be > 0"),
        (["--nu", "-1"], "--nu must be > 0"),
        (["--mode", "grid"], "invalid choice 'grid' for argument '--mode'. Expected one of: chain, pair, table"),
    ],
)
def test_bad_input(flags, needle, tmp_path, capsys):
    # in process: main returns 2, or the CLI parser (a bad --mode) exits with 2
    try:
        code = toy.main([*flags, "--out-dir", str(tmp_path / "out")])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_stabilized_is_every_component_inside_the_tolerance_over_the_second_half():
    H, tol = 8, 0.05  # states x_0 .. x_8; the second half is x_5 .. x_8
    xs = torch.zeros(H + 1, 6, 2)
    xs[:5, 0, 0] = 3.0  # far away up to x_4, then inside: stabilized
    xs[5, 1, 0] = 0.06  # out at x_5, the first state of the second half
    xs[8, 2, 1] = -0.051  # the velocity component counts too, at the last state
    xs[6, 3, 0] = 0.05  # strict: on the tolerance is outside
    xs[5:, 4] = 0.049  # inside throughout the second half
    xs[:, 5] = 0.0  # at the origin
    assert toy.stabilized(xs, tol).tolist() == [True, False, False, False, True, True]


def test_evaluate_zero_policy_against_closed_form_and_the_90_percent_rule():
    # a = 0: q_t = q0 + t v0, v_t = v0; stabilized iff max(|v0|, max_{t = 5..8} |q0 + t v0|) < tol. The tolerance
    # is put between the 9th and 10th of these maxima over a 10-state bank: exactly 9 / 10 = 90 % are stabilized
    args = toy.Args(eval_bank_size=10, eval_horizon=8, gamma=0.9)
    x0 = toy.sample_initial(torch.Generator().manual_seed(toy.EVAL_SEED), 10, 2, args.theta, args.nu).double()
    q0, v0 = x0[:, 0], x0[:, 1]
    worst = torch.stack([(q0 + t * v0).abs() for t in range(5, 9)] + [v0.abs()]).max(dim=0).values
    ranked = worst.sort().values
    assert ranked[9] - ranked[8] > 1e-3  # a clear gap (float32 plant vs float64 closed form)
    args.tolerance = float(ranked[8] + ranked[9]) / 2
    ev = toy.evaluate(args, lambda obs: torch.zeros(obs.shape[0]), 2, 2)
    assert ev["stabilized_fraction"] == 0.9 and toy.stabilizes(ev["stabilized_fraction"])
    expected_return = -sum(args.gamma**t * (q0 + t * v0) ** 2 for t in range(8)).mean().item()
    assert ev["discounted_return"] == pytest.approx(expected_return, rel=1e-5)
    assert ev["final_abs_q"] == pytest.approx((q0 + 8 * v0).abs().mean().item(), rel=1e-5)


def test_chain_table_counts_seeds_at_90_percent_of_the_bank():
    assert toy.stabilizes(0.9) and toy.stabilizes(1.0) and not toy.stabilizes(0.899)
    fractions = {(2, 1): [0.9, 0.5, 0.95], (2, 2): [1.0, 1.0, 0.899]}
    final_q = {(2, 1): [0.01, 0.2, 0.03], (2, 2): [0.001, 0.002, 0.003]}
    rows = [
        dict(
            order=d,
            obs_order=k,
            seed=s,
            stabilized_fraction=f,
            stabilizes=toy.stabilizes(f),
            final_abs_q=final_q[d, k][s],
        )
        for (d, k), fs in fractions.items()
        for s, f in enumerate(fs)
    ]
    lines = toy.chain_table_lines(rows, (2,))
    # (2, 1): mean 0.78333, population std sqrt(0.121667 / 3) = 0.20138; (2, 2): mean 0.96633, std 0.047612
    assert lines[2:] == ["| 2 | 1 | 2/3 | 0.783 ± 0.201 | 0.08 |", "| 2 | 2 (full) | 2/3 | 0.966 ± 0.048 | 0.002 |"]


def test_bad_output_folder_and_batch_one_line_exit_2(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    for flags, needle in (
        (["--out-dir", str(blocker)], f"--out-dir {blocker}: it exists and is not a directory"),
        (["--out-dir", str(blocker / "out")], f"--out-dir {blocker / 'out'}: {blocker} is not a directory"),
        (
            ["--num-envs", "3", "--horizon", "5", "--out-dir", str(tmp_path / "out")],
            "num_envs * horizon = 15 is not divisible by --minibatches 4",
        ),
    ):
        assert toy.main(flags) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
    assert os.listdir(tmp_path) == ["a_file"]


def test_a_record_of_other_settings_is_refused_and_left_as_it_is(tmp_path, capsys):
    import hashlib
    import shutil

    out = tmp_path / "toy"
    out.mkdir()
    shutil.copy(os.path.join(ROOT, "results", "toy", "double_integrator_s0.json"), out)
    before = hashlib.sha256((out / "double_integrator_s0.json").read_bytes()).hexdigest()
    assert toy.main(["--iterations", "3", "--out-dir", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "made with other settings (iterations: 150 -> 3)" in err[0]
    assert sorted(os.listdir(out)) == ["double_integrator_s0.json"]
    assert hashlib.sha256((out / "double_integrator_s0.json").read_bytes()).hexdigest() == before
