"""to_ipopt.py: dynamics parity with MuJoCo, the NLP, the dwell metric, Appendix B's nullspace analysis, CLI."""

import json
import os
import shutil

import mujoco
import numpy as np
import pytest

import to_ipopt as to


def mujoco_step(plant, model, s, tau):
    d = mujoco.MjData(model)
    d.qpos[:], d.qvel[:] = s[:2], s[2:]
    joint = model.actuator_trnid[0, 0]
    d.ctrl[0] = tau[joint] / plant.gear[joint]
    for _ in range(plant.substeps):
        mujoco.mj_step(model, d)
    return np.concatenate([d.qpos, d.qvel])


@pytest.mark.parametrize("task", ["acrobot", "pendubot"])
@pytest.mark.parametrize("damping, armature", [(0.0, 0.0), (0.3, 0.05)])
def test_casadi_step_matches_mujoco(task, damping, armature):
    # the MJCF as shipped, and a copy with damping and armature, which the CasADi model must read from the model
    model = mujoco.MjModel.from_xml_path(os.path.join(to.ASSETS, to.TASK_XML[task]))
    model.dof_damping[:] = damping
    model.dof_armature[:] = armature
    plant = to.load_plant(task, model)
    assert plant.substeps == 2 and plant.tau_max.max() == model.actuator_gear[0, 0]
    rng = np.random.default_rng(0)
    for _ in range(30):
        s = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.uniform(-10, 10, 2)])
        tau = np.zeros(2)
        tau[model.actuator_trnid[0, 0]] = rng.uniform(-1, 1) * plant.tau_max.max()
        ours = np.asarray(plant.step(s, tau)).ravel()
        np.testing.assert_allclose(ours, mujoco_step(plant, model, s, tau), rtol=0, atol=1e-11)


def test_reward_hand_values():
    s = np.array([[0.1], [0.2], [1.0], [2.0]])  # theta1, theta2 (relative), speeds
    # 1 - 3 (0.1^2 + 0.3^2) - 0.5 (1 + 4) = 1 - 0.3 - 2.5
    assert to.reward_to(s, 0.5)[0] == pytest.approx(-1.8)
    assert to.reward_to(np.zeros((4, 1)), 7.0)[0] == pytest.approx(1.0)


@pytest.mark.parametrize("task", ["acrobot", "pendubot"])
def test_success_predicate_and_dwell(task):
    states = np.array(
        [
            [0.1, -0.05, 0.4, -0.4],  # inside
            [2 * np.pi + 0.1, 0.0, 0.0, 0.0],  # a full turn away: wrapped, inside
            [0.1, 0.1, 0.0, 0.0],  # theta2a = 0.2: outside
            [0.0, 0.0, 0.0, 0.6],  # speed: outside
            [np.nan] * 4,  # diverged replay: outside
        ]
    )
    assert to.inside_success_set(task, states).tolist() == [True, True, False, False, False]
    inside, outside = [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.6]
    trajectory = np.array([inside, inside, outside, inside, inside, inside, outside])
    assert to.dwell_and_success(task, trajectory) == (pytest.approx(3 / 60), True)  # eq. 7: 3 steps at 60 Hz
    assert to.dwell_and_success(task, np.array([outside] * 5)) == (0.0, False)


def test_hanging_bank_is_fixed_near_hanging_and_the_same_for_both_plants():
    bank = to.hanging_bank("acrobot", 16, 0)
    np.testing.assert_array_equal(bank, to.hanging_bank("pendubot", 16, 0))
    assert np.all(np.abs(bank[:, 0] - np.pi) <= 0.2) and np.all(np.abs(bank[:, 1:]) <= 0.2)  # U(-0.2, 0.2) noise


def test_the_committed_records_start_where_the_bank_of_their_config_does():
    recorded = os.path.join(os.path.dirname(__file__), os.pardir, "results", "to_ipopt")
    with open(os.path.join(recorded, "config.json")) as f:
        config = json.load(f)
    with open(os.path.join(recorded, "records.jsonl")) as f:
        records = [json.loads(line) for line in f if line.strip()]
    for task in config["tasks"]:
        bank = to.hanging_bank(task, config["bank_size"], config["bank_seed"])
        for r in (r for r in records if r["task"] == task):
            assert r["initial_state"] == bank[r["start"]].tolist()  # exactly


def test_nullspace_analysis_on_a_known_kernel():
    # w = (x, y, z), constraint x = y, objective z^2 / 2: ker J = span{(1,1,0), (0,0,1)}, ker H = span{e1, e2},
    # so ker H ∩ ker J = span{(1,1,0)} and the reduced Hessian has singular values {0, 1}
    hessian, jacobian = np.diag([0.0, 0.0, 1.0]), np.array([[1.0, -1.0, 0.0]])
    out = to.nullspace_analysis(hessian, jacobian)
    assert out["nullspace_dim"] == 2 and out["kernel_intersection_dim"] == 1
    np.testing.assert_allclose(out["reduced_hessian_smallest_sv"], [0.0, 1.0], atol=1e-12)
    assert out["reduced_hessian_condition"] == np.inf
    # a weight on x too (as a velocity weight beta > 0 does): Z = {(1,1,0)/sqrt2, e3}, Z^T H Z = diag(1/2, 1)
    out = to.nullspace_analysis(np.diag([1.0, 0.0, 1.0]), jacobian)
    assert out["kernel_intersection_dim"] == 0
    np.testing.assert_allclose(out["reduced_hessian_smallest_sv"], [0.5, 1.0], atol=1e-12)
    # a rank-deficient Jacobian (the same constraint twice) takes the SVD path and gives the same basis dimension
    assert to.nullspace_analysis(hessian, np.vstack([jacobian, 2 * jacobian]))["kernel_intersection_dim"] == 1
    basis = to.nullspace_basis(np.vstack([jacobian, 2 * jacobian]))
    np.testing.assert_allclose(basis.T @ basis, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(jacobian @ basis, 0, atol=1e-12)


@pytest.fixture(scope="module")
def short_nlp():
    return to.SwingUpNLP(to.load_plant("pendubot"), horizon=30, speed_bound=20.0, max_iter=300, tol=1e-8)


def test_objective_hessian_is_singular_without_velocity_weight(short_nlp):
    # Appendix B: H_f has rank 2 per post-step state (angles only) at beta = 0, 4 per state for beta > 0; M = 0
    w = short_nlp.initial_guess(to.hanging_bank("acrobot", 1, 0)[0])
    free = short_nlp.free_columns()
    for beta, rank in ((0.0, 2 * 30), (1.0, 4 * 30)):
        hessian = np.asarray(short_nlp.hessian_f(w, beta).full())[np.ix_(free, free)]
        assert np.linalg.matrix_rank(hessian) == rank
    cond0 = to.analyze_solution(short_nlp, w, 0.0)["reduced_hessian_condition"]
    cond1 = to.analyze_solution(short_nlp, w, 1.0)["reduced_hessian_condition"]
    assert cond0 > 100 * cond1


def test_short_solve_converges_and_satisfies_dynamics(short_nlp):
    s0 = to.hanging_bank("acrobot", 1, 0)[0]
    record, w = to.solve_one(short_nlp, s0, 1.0, short_nlp.initial_guess(s0), analyze=True)
    assert record["success"] and record["status"] == "Solve_Succeeded"
    assert record["max_dynamics_violation"] < 1e-8
    assert record["replay_max_state_error"] < 1e-5  # 0.5 s horizon: open-loop replay still tracks the NLP
    states, torques = short_nlp.trajectory(w)
    assert np.abs(torques[:, 0]).max() <= 14.0 + 1e-6 and np.all(torques[:, 1] == 0)  # pendubot: shoulder only
    assert record["nullspace_dim"] == 30 and record["kernel_intersection_dim"] == 0
    # the optimizer did better than doing nothing (zero torque from the same start)
    passive = to.mujoco_replay(short_nlp.plant, s0, np.zeros((30, 2)))
    assert -record["objective"] > to.reward_to(passive.T, 1.0).sum()


def test_cli_smoke_resume_and_errors(tmp_path, capsys):
    out = str(tmp_path / "sweep")
    argv = [
        "--tasks",
        "acrobot",
        "--betas",
        "0",
        "1",
        "--bank-size",
        "1",
        "--horizon",
        "20",
        "--out-dir",
        out,
        "--no-progress",
        "--no-hessian-analysis",
        "--no-jit",
    ]
    assert to.main(argv) == 0
    for name in ("config.json", "records.jsonl", "records.csv", "summary.json", "table.md", "dwell_vs_beta.png"):
        assert os.path.exists(os.path.join(out, name))
    with open(os.path.join(out, "records.jsonl")) as f:
        records = [json.loads(line) for line in f]
    # every guess at every beta, in the protocol's order; warm-down visits the betas in descending order
    assert [(r["init"], r["beta"]) for r in records] == [
        ("hold", 0.0),
        ("hold", 1.0),
        ("swing", 0.0),
        ("swing", 1.0),
        ("warm-up", 0.0),
        ("warm-up", 1.0),
        ("warm-down", 1.0),
        ("warm-down", 0.0),
    ]
    by = {(r["init"], r["beta"]): r for r in records}
    # chain heads are hold's solves; the other chain members start from the previous beta's solution
    assert by[("warm-up", 0.0)]["objective"] == by[("hold", 0.0)]["objective"]
    assert by[("warm-down", 1.0)]["objective"] == by[("hold", 1.0)]["objective"]
    assert (
        by[("warm-up", 1.0)]["guess_from"] == "warm-up beta=0"
        and by[("warm-down", 0.0)]["guess_from"] == "warm-down beta=1"
    )
    with open(os.path.join(out, "records.csv")) as f:
        assert len(f.readlines()) == 1 + 8
    assert to.main(argv) == 0  # same config: everything is already there, nothing is solved again
    with open(os.path.join(out, "records.jsonl")) as f:
        assert len(f.readlines()) == 8
    with open(os.path.join(out, "records.jsonl")) as f:
        lines = f.readlines()
    with open(os.path.join(out, "records.jsonl"), "w") as f:
        f.writelines(lines[:3])  # a sweep stopped part-way: --report-only tabulates what is there, solves nothing
    assert to.main(argv + ["--report-only"]) == 0
    with open(os.path.join(out, "records.jsonl")) as f:
        assert len(f.readlines()) == 3
    with open(os.path.join(out, "summary.json")) as f:
        rows = {r["init"]: r for r in json.load(f)["acrobot"] if r["beta"] == 0.0}
    assert sorted(rows) == ["best", "hold", "swing"] and rows["hold"]["n"] == 1
    capsys.readouterr()
    assert to.main([a if a != "20" else "21" for a in argv]) == 2  # another config in the same folder is refused
    assert "other settings (horizon)" in capsys.readouterr().err
    bad = str(tmp_path / "bad")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for argv_bad, message, folder in (
        (["--betas", "-1"], "--betas -1.0", bad),
        (["--bank-size", "0"], "--bank-size 0", bad),
        (["--jobs", "0"], "--jobs 0", bad),
        (["--inits", "hold", "hold"], "--inits hold hold", bad),
        ([], f"--out-dir {a_file}: it exists and is not a directory", str(a_file)),
        (
            [],
            f"--out-dir {a_file}/sub: {a_file} is not a directory, so the folder cannot be created",
            str(a_file / "sub"),
        ),
    ):
        assert to.main(argv_bad + ["--out-dir", folder]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
        assert not os.path.exists(bad) and a_file.read_text() == "x"
    for argv_bad, message, allowed in (
        (
            ["--inits", "cold"],
            "invalid choice 'cold'",
            "Expected one of: hold, swing, warm-down, warm-up",
        ),  # the parser's
        (["--tasks", "cartpole"], "invalid choice 'cartpole'", "Expected one of: acrobot, pendubot"),
    ):
        with pytest.raises(SystemExit) as exit_info:
            to.main(argv_bad + ["--out-dir", bad])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and not os.path.exists(bad)
        assert message in err and allowed in err, err
        assert len(err.strip().splitlines()) == 1, err


def test_jit_compiled_nlp_is_the_same_problem(short_nlp):
    # the compiled functions are the same functions: equal objective and constraints at any w, and one solve from
    # the same guess reaches the same optimum within IPOPT's tolerance
    compiled = to.SwingUpNLP(short_nlp.plant, horizon=30, speed_bound=20.0, max_iter=300, tol=1e-8, jit=True)
    w = np.random.default_rng(0).normal(size=short_nlp.n_w)
    np.testing.assert_allclose(
        np.asarray(compiled.constraint_fn(w)), np.asarray(short_nlp.constraint_fn(w)), rtol=0, atol=1e-12
    )
    assert float(compiled.objective_fn(w, 0.7)) == pytest.approx(float(short_nlp.objective_fn(w, 0.7)), rel=1e-14)
    s0 = to.hanging_bank("acrobot", 1, 0)[0]
    fast, _ = to.solve_one(compiled, s0, 1.0, compiled.initial_guess(s0), analyze=False)
    slow, _ = to.solve_one(short_nlp, s0, 1.0, short_nlp.initial_guess(s0), analyze=False)
    assert fast["success"] and fast["objective"] == pytest.approx(slow["objective"], rel=1e-8)


def test_banded_nullspace_spans_the_same_subspace_as_a_dense_qr(short_nlp):
    w = short_nlp.initial_guess(to.hanging_bank("acrobot", 1, 0)[0]) + np.random.default_rng(1).normal(
        size=short_nlp.n_w
    )
    jacobian = to.dense(short_nlp.jacobian_g(w))[:, short_nlp.free_columns()]
    basis = to.nullspace_basis(jacobian)
    q, _ = np.linalg.qr(jacobian.T, mode="complete")
    reference = q[:, jacobian.shape[0] :]
    np.testing.assert_allclose(basis.T @ basis, np.eye(basis.shape[1]), atol=1e-12)
    np.testing.assert_allclose(basis @ basis.T, reference @ reference.T, atol=1e-10)  # the same projector


def test_swing_guess_ramps_to_upright_then_holds(short_nlp):
    s0 = np.array([3.0, -0.1, 0.2, 0.05])
    w = short_nlp.swing_guess(s0, ramp_steps=10)
    states = w[short_nlp.state_index]
    np.testing.assert_array_equal(states[0], s0)  # the start itself (fixed by bounds)
    np.testing.assert_allclose(states[5, :2], [1.5, -0.05])  # halfway along the ramp
    np.testing.assert_allclose(states[5, 2:], [-3.0 * 6, 0.1 * 6])  # ramp speed: -angle0 * 60 Hz / 10 steps
    np.testing.assert_array_equal(states[10:, :2], 0.0)
    np.testing.assert_array_equal(states[11:, 2:], 0.0)
    np.testing.assert_array_equal(w[short_nlp.action_index], 0.0)
    assert to.chain("warm-down", [0.0, 2.0, 0.5]) == [2.0, 0.5, 0.0]
    assert to.chain("warm-up", [2.0, 0.0]) == to.chain("swing", [2.0, 0.0]) == [0.0, 2.0]


def test_interrupted_sweep_resumes_to_the_same_records(tmp_path):
    # warm chains need the previous solution: cached in solutions/, or (in a fresh clone, without the cache)
    # solved again from the chain's head; both give the records of the uninterrupted sweep
    argv = [
        "--tasks",
        "pendubot",
        "--betas",
        "0",
        "0.5",
        "2",
        "--bank-size",
        "1",
        "--horizon",
        "25",
        "--no-progress",
        "--no-hessian-analysis",
        "--no-jit",
    ]
    full, cut, fresh = str(tmp_path / "full"), str(tmp_path / "cut"), str(tmp_path / "fresh")
    assert to.main(argv + ["--out-dir", full]) == 0 and to.main(argv + ["--jobs", "2", "--out-dir", cut]) == 0

    def load(folder):
        with open(os.path.join(folder, "records.jsonl")) as f:
            return sorted(
                (r["init"], r["beta"], r["objective"], r["iterations"], r["guess_from"]) for r in map(json.loads, f)
            )

    assert load(cut) == load(full)  # two worker processes: the same records
    shutil.copytree(cut, fresh)
    for folder in (cut, fresh):
        with open(os.path.join(folder, "records.jsonl")) as f:
            lines = f.readlines()
        with open(os.path.join(folder, "records.jsonl"), "w") as f:
            f.writelines(lines[:7])  # as if stopped in the middle of the warm-up chain
    shutil.rmtree(os.path.join(fresh, "solutions"))
    for folder in (cut, fresh):
        assert to.main(argv + ["--out-dir", folder]) == 0
        assert load(folder) == load(full)


def record(init, start, beta, objective, dwell, success=True, violation=0.0):
    return dict(
        task="acrobot",
        start=start,
        init=init,
        beta=beta,
        objective=objective,
        dwell_nlp_s=dwell,
        dwell_replay_s=dwell / 2,
        success=success,
        max_dynamics_violation=violation,
        iterations=10,
        wall_s=1.0,
        reduced_hessian_condition=100.0,
        kernel_intersection_dim=0,
    )


def test_summary_counts_only_valid_solves_and_picks_the_best_guess_by_objective():
    records = [
        record("hold", 0, 0.0, objective=5.0, dwell=1.0),
        record("swing", 0, 0.0, objective=3.0, dwell=4.0),  # start 0: swing is best
        record("hold", 1, 0.0, objective=2.0, dwell=9.0, success=False),  # iteration limit: never counted
        record("swing", 1, 0.0, objective=4.0, dwell=2.0, violation=1e-3),  # infeasible: never counted
        record("hold", 2, 0.0, objective=1.0, dwell=3.0),
        record("swing", 2, 0.0, objective=1.0, dwell=5.0),  # tie: the first in INITS order (hold)
    ]
    rows = {r["init"]: r for r in to.summarize(records)["acrobot"]}
    assert rows["hold"]["n"] == 3 and rows["hold"]["n_valid"] == 2
    assert rows["hold"]["dwell_nlp_mean"] == pytest.approx(2.0)  # (1 + 3) / 2: start 1 left out, and marked
    assert rows["hold"]["solved_fraction"] == pytest.approx(2 / 3) and rows["swing"][
        "feasible_fraction"
    ] == pytest.approx(2 / 3)
    assert rows["swing"]["dwell_nlp_mean"] == pytest.approx(4.5) and rows["swing"]["dwell_nlp_std"] == pytest.approx(
        0.5
    )
    best = rows["best"]
    assert best["n"] == 3 and best["n_valid"] == 2  # start 1 has no valid solve at all
    assert best["dwell_nlp_mean"] == pytest.approx((4.0 + 3.0) / 2) and best["chosen"] == {"hold": 1, "swing": 1}
    assert best["dwell_replay_mean"] == pytest.approx(1.75)
    # no valid solve: the mean is missing, not zero
    rows = {r["init"]: r for r in to.summarize([record("hold", 0, 1.0, 1.0, 2.0, success=False)])["acrobot"]}
    assert rows["hold"]["dwell_nlp_mean"] is None and rows["best"]["n_valid"] == 0
    assert "— (0/1)" in to.format_table(to.summarize([record("hold", 0, 1.0, 1.0, 2.0, success=False)]))


def test_solve_time_benchmark_smoke(tmp_path, capsys):
    # benchmarks/ipopt_solve_time.py: the compiled and the interpreted NLP reach the same optimum from one guess
    from benchmarks import ipopt_solve_time

    out = tmp_path / "t.jsonl"
    assert ipopt_solve_time.main(["--tasks", "acrobot", "--betas", "1", "--horizon", "20", "--out", str(out)]) == 0
    (row,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert row["jit_status"] == row["no_jit_status"] == "Solve_Succeeded"
    assert row["jit_objective"] == pytest.approx(row["no_jit_objective"], rel=1e-6)
    capsys.readouterr()
    assert ipopt_solve_time.main(["--report", str(out)]) == 0  # the per-beta table of that line
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 3 and table[2].startswith("| acrobot | 1 | 0 | 1 of 1 |"), table
    assert ipopt_solve_time.main(["--tasks", "cartpole"]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("error: --tasks cartpole")


def test_solve_time_benchmark_passes_ipopt_options_and_jit_only(tmp_path, capsys):
    # --ipopt-option reaches IPOPT (a 1-iteration limit stops the solve there) and is recorded; --jit-only leaves the
    # interpreted solve out; a malformed option is a one-line error with exit status 2
    from benchmarks import ipopt_solve_time

    out = tmp_path / "t.jsonl"
    argv = ["--tasks", "acrobot", "--betas", "1", "--horizon", "20", "--jit-only", "--out", str(out)]
    assert ipopt_solve_time.main([*argv, "--ipopt-option", "max_iter=1", "mu_strategy=adaptive"]) == 0
    (row,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert row["ipopt_options"] == {"max_iter": 1, "mu_strategy": "adaptive"}
    assert row["jit_iterations"] == 1 and row["jit_status"] == "Maximum_Iterations_Exceeded"
    assert row["no_jit_status"] is None and "speedup" not in row
    capsys.readouterr()
    assert ipopt_solve_time.main(["--report", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[2].endswith("| – | – |")
    assert ipopt_solve_time.main(["--ipopt-option", "max_iter"]) == 2
    assert "NAME=VALUE" in capsys.readouterr().err
