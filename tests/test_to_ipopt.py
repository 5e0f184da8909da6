"""to_ipopt.py: dynamics parity with MuJoCo, the NLP, the dwell metric, Appendix B's nullspace analysis, CLI."""
import json
import os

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


def test_success_predicate_and_dwell():
    inside = to.inside_success_set(np.array([
        [0.1, -0.05, 0.4, -0.4],          # inside
        [2 * np.pi + 0.1, 0.0, 0.0, 0.0],  # a full turn away: wrapped, inside
        [0.1, 0.1, 0.0, 0.0],             # theta2a = 0.2: outside
        [0.0, 0.0, 0.0, 0.6],             # speed: outside
        [np.nan] * 4,                      # diverged replay: outside
    ]))
    assert inside.tolist() == [True, True, False, False, False]
    assert to.stable_dwell(np.array([1, 1, 0, 1, 1, 1, 0], bool), 0.5) == 1.5
    assert to.stable_dwell(np.zeros(5, bool), 0.5) == 0.0


def test_hanging_bank_is_fixed_and_near_hanging():
    bank = to.hanging_bank(16, 0)
    np.testing.assert_array_equal(bank, to.hanging_bank(16, 0))
    assert np.all(np.abs(bank[:, 0] - np.pi) <= to.INIT_NOISE) and np.all(np.abs(bank[:, 1:]) <= to.INIT_NOISE)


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
    w = short_nlp.initial_guess(to.hanging_bank(1, 0)[0])
    free = short_nlp.free_columns()
    for beta, rank in ((0.0, 2 * 30), (1.0, 4 * 30)):
        hessian = np.asarray(short_nlp.hessian_f(w, beta).full())[np.ix_(free, free)]
        assert np.linalg.matrix_rank(hessian) == rank
    cond0 = to.analyze_solution(short_nlp, w, 0.0)["reduced_hessian_condition"]
    cond1 = to.analyze_solution(short_nlp, w, 1.0)["reduced_hessian_condition"]
    assert cond0 > 100 * cond1


def test_short_solve_converges_and_satisfies_dynamics(short_nlp):
    s0 = to.hanging_bank(1, 0)[0]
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
    argv = ["--tasks", "acrobot", "--betas", "0", "1", "--bank-size", "1", "--horizon", "20", "--out-dir", out,
            "--no-progress", "--no-hessian-analysis"]
    assert to.main(argv) == 0
    for name in ("config.json", "records.jsonl", "records.csv", "summary.json", "dwell_vs_beta.png"):
        assert os.path.exists(os.path.join(out, name))
    with open(os.path.join(out, "records.jsonl")) as f:
        records = [json.loads(line) for line in f]
    assert [(r["task"], r["start"], r["beta"]) for r in records] == [("acrobot", 0, 0.0), ("acrobot", 0, 1.0)]
    assert to.main(argv) == 0  # same config: everything is already there, nothing is solved again
    with open(os.path.join(out, "records.jsonl")) as f:
        assert len(f.readlines()) == 2
    capsys.readouterr()
    assert to.main([a if a != "20" else "21" for a in argv]) == 2  # another config in the same folder is refused
    assert "other settings (horizon)" in capsys.readouterr().err
    bad = str(tmp_path / "bad")
    for argv_bad, message in ((["--tasks", "cartpole"], "--tasks cartpole"), (["--betas", "-1"], "--betas -1.0"),
                              (["--bank-size", "0"], "--bank-size 0")):
        assert to.main(argv_bad + ["--out-dir", bad]) == 2
        assert message in capsys.readouterr().err
        assert not os.path.exists(bad)


def test_interrupted_sweep_resumes_to_the_same_records(tmp_path):
    # warm starts chain the betas; a resumed sweep re-solves the recorded betas to rebuild the same warm start
    argv = ["--tasks", "pendubot", "--betas", "0", "0.5", "2", "--bank-size", "1", "--horizon", "25",
            "--no-progress", "--no-hessian-analysis"]
    full, cut = str(tmp_path / "full"), str(tmp_path / "cut")
    assert to.main(argv + ["--out-dir", full]) == 0 and to.main(argv + ["--out-dir", cut]) == 0
    with open(os.path.join(cut, "records.jsonl")) as f:
        lines = f.readlines()
    with open(os.path.join(cut, "records.jsonl"), "w") as f:
        f.writelines(lines[:1])  # as if stopped after the first beta
    assert to.main(argv + ["--out-dir", cut]) == 0
    def load(folder):
        with open(os.path.join(folder, "records.jsonl")) as f:
            return [(r["beta"], r["objective"], r["iterations"]) for r in map(json.loads, f)]
    assert load(cut) == load(full)
