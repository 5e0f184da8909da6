"""The Quadcopter and Franka Reach rows of ppo_stabilize.py: kinematics, rotations, rewards and predicates against
hand values, the env's Franka success on hand-built states, the per-dof speed clamps, the hover action, the
--franka-target flag, and a CLI smoke test per task."""

import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from test_ppo_stabilize import check_finished_run, stepped_by_hand
from tiny import tiny_run_flags

import ppo_stabilize as ps
from stabilize_utils import ASSETS
from stabilize_utils.arrays import PhysState, matrix_to_quat, quat_to_matrix
from stabilize_utils.cli import ConfigError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

TINY = tiny_run_flags()
QUAD, FRANKA, PARTIAL = ps.TASKS["quadcopter"], ps.FRANKA_TARGETS["full"], ps.FRANKA_TARGETS["partial"]


def run_cli(*args):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *args], capture_output=True, text=True, timeout=300
    )


def phys(qpos, qvel, goal):
    as2d = lambda x: np.atleast_2d(np.asarray(x, float))  # noqa: E731
    qpos, qvel, goal = as2d(qpos), as2d(qvel), as2d(goal)
    return PhysState(qpos, qvel, np.zeros((len(qpos), 0)), goal)


def axis_angle_quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


# --- rotations ---
def test_quaternion_matrix_and_geodesic_hand_values():
    rot = quat_to_matrix(axis_angle_quat([0, 0, 1], math.pi / 2)[None])[0]
    np.testing.assert_allclose(rot, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    rng = np.random.default_rng(0)
    quats = rng.normal(size=(20, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    back = matrix_to_quat(quat_to_matrix(quats))
    np.testing.assert_allclose(back, quats * np.sign(quats[:, :1]), atol=1e-12)  # same rotation, w >= 0
    for i in range(5):  # agrees with MuJoCo's converter
        expected = np.zeros(9)
        mujoco.mju_quat2Mat(expected, quats[i])
        np.testing.assert_allclose(quat_to_matrix(quats[i : i + 1])[0].ravel(), expected, atol=1e-12)
    eye = np.eye(3)[None]
    for axis in ([1, 0, 0], [0.3, -1, 2]):
        turned = quat_to_matrix(axis_angle_quat(axis, 0.3)[None])
        assert ps.geodesic_angle(eye, turned)[0] == pytest.approx(0.3)
    assert ps.geodesic_angle(eye, quat_to_matrix(axis_angle_quat([0, 1, 0], math.pi)[None]))[0] == pytest.approx(
        math.pi
    )


# --- quadcopter ---
def test_quadcopter_reward_and_observation_hand_values():
    level = [0, 0, 1, 1, 0, 0, 0]
    r0, e_v = QUAD.reward_terms(phys(level, np.zeros(6), [0, 0, 1]))
    assert r0[0] == pytest.approx(1.0) and e_v[0] == 0.0
    # d_p = 0.8 m, tilted 0.4 rad about x: e_R = 1 - cos^2(0.2), r0 = 1 - 3 tanh(1) - sin^2(0.2)
    tilted = [0, 0, 1, *axis_angle_quat([1, 0, 0], 0.4)]
    r0, _ = QUAD.reward_terms(phys(tilted, np.zeros(6), [0.8, 0, 1]))
    assert r0[0] == pytest.approx(1 - 3 * math.tanh(1.0) - math.sin(0.2) ** 2)
    # yaw counts too (q* = the level, yaw-0 start attitude): 90 degrees of yaw, e_R = 1 - cos^2(pi / 4) = 0.5
    yawed = [0, 0, 1, *axis_angle_quat([0, 0, 1], math.pi / 2)]
    assert QUAD.reward_terms(phys(yawed, np.zeros(6), [0, 0, 1]))[0][0] == pytest.approx(0.5)
    # yawed 90 degrees, flying along world x at 1 m/s: body velocity (0, -1, 0); goal 1 m along world x is body -y
    s = phys(yawed, [1, 0, 0, 0.1, 0.2, 0.3], [1, 0, 1])
    assert QUAD.reward_terms(s)[1][0] == pytest.approx(1.0)
    obs = QUAD.observe(s, True)[0]  # v_body, omega, projected gravity, heading (body x in world), goal in body
    np.testing.assert_allclose(obs, [0, -1, 0, 0.1, 0.2, 0.3, 0, 0, -1, 0, 1, 0, 0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(QUAD.observe(s, False)[0], obs[6:])


@pytest.mark.parametrize(
    "qpos, qvel, goal, inside",
    [
        ([0, 0, 1, 1, 0, 0, 0], [0.1, 0, 0, 0, 0.2, 0], [0.05, 0.05, 1], True),
        ([0, 0, 1, *axis_angle_quat([1, 1, 0], 0.14)], np.zeros(6), [0, 0, 1], True),
        ([0, 0, 1, *axis_angle_quat([1, 1, 0], 0.16)], np.zeros(6), [0, 0, 1], False),  # tilt
        ([0, 0, 1, 1, 0, 0, 0], np.zeros(6), [0.08, 0.08, 1], False),  # d_p = 0.113
        ([0, 0, 1, 1, 0, 0, 0], [0.15, 0.15, 0, 0, 0, 0], [0, 0, 1], False),  # ||v|| = 0.21
        ([0, 0, 1, 1, 0, 0, 0], [0, 0, 0, 0.25, 0.25, 0], [0, 0, 1], False),  # ||omega|| = 0.35
    ],
)
def test_quadcopter_success_predicate(qpos, qvel, goal, inside):
    assert bool(QUAD.success(phys(qpos, qvel, goal))[0]) is inside


def test_quadcopter_hover_action_balances_gravity():
    env = ps.StabilizeVecEnv(QUAD, 2, sim_threads=1)
    goal = np.array([[0, 0, 0.5], [0, 0, 0.5]])
    env.reset_to(np.tile([0, 0, 0.5, 1, 0, 0, 0], (2, 1)), np.zeros((2, 6)), goal)
    hover = np.array([[2 / 1.9 - 1, 0, 0, 0]] * 2)
    for _ in range(100):  # 2 s
        _, reward, _, _, info = env.step(hover)
    np.testing.assert_allclose(env.state[:, 1:4], [[0, 0, 0.5]] * 2, atol=1e-9)
    assert info["success"].all() and np.allclose(reward, 1.0)
    env.reset_to(np.tile([0, 0, 0.5, 1, 0, 0, 0], (2, 1)), np.zeros((2, 6)), goal)
    for _ in range(100):
        env.step(np.array([[-1, 0, 0, 0]] * 2))  # no thrust: falls onto the floor and stays there, no termination
    assert 0.0 < env.state[0, 3] < 0.05


def test_quadcopter_starts_and_goals():
    qpos, qvel, goal = QUAD.sample_initial(np.random.default_rng(0), 1000)
    assert np.all(qpos == [0, 0, 0.5, 1, 0, 0, 0]) and np.all(qvel == 0)
    assert np.abs(goal[:, :2]).max() <= 2 and goal[:, 2].min() >= 0.5 and goal[:, 2].max() <= 1.5


# --- Franka ---
def test_panda_forward_kinematics_matches_dh_table_and_mjcf():
    pos, _ = ps.panda_hand_pose(np.zeros((1, 7)))
    np.testing.assert_allclose(
        pos[0], [0.088, 0, 0.926], atol=1e-12
    )  # Franka's published kinematics: hand origin at q = 0
    home = np.array([[0, 0, 0, -1.57079, 0, 1.57079, -0.7853]])
    np.testing.assert_allclose(ps.panda_hand_pose(home)[0][0], [0.5545, 0, 0.6245], atol=1e-4)  # menagerie home key
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, "franka.xml"))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    q = rng.uniform(ps.PANDA_LIMITS[:, 0], ps.PANDA_LIMITS[:, 1], (100, 7))
    pos, rot = ps.panda_hand_pose(q)
    for i in range(len(q)):
        data.qpos[:] = q[i]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(data.site_xpos[0], pos[i], atol=1e-9)
        np.testing.assert_allclose(data.site_xmat[0].reshape(3, 3), rot[i], atol=1e-9)
    np.testing.assert_allclose(model.jnt_range, ps.PANDA_LIMITS)


def test_franka_servo_is_a_pd_on_default_offset_targets():
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, "franka.xml"))
    data = mujoco.MjData(model)
    data.qpos[:] = ps.PANDA_DEFAULT + 0.01
    data.qvel[:] = 0.1
    data.ctrl[:] = 0.2  # target = default + 0.1
    mujoco.mj_forward(model, data)
    expected = np.clip(
        80 * (ps.PANDA_DEFAULT + 0.1 - data.qpos) - 4 * data.qvel,
        -model.actuator_forcerange[:, 1],
        model.actuator_forcerange[:, 1],
    )
    np.testing.assert_allclose(data.actuator_force, expected, atol=1e-9)


def franka_goal(q_target):
    pos, rot = ps.panda_hand_pose(np.atleast_2d(q_target))
    return np.concatenate([np.atleast_2d(q_target), pos, matrix_to_quat(rot)], axis=1)


def test_franka_full_and_partial_rewards_hand_values():
    q_star = ps.PANDA_DEFAULT.copy()
    goal = franka_goal(q_star)
    for task in (FRANKA, PARTIAL):
        r0, e_v = task.reward_terms(phys(q_star, np.ones(7), goal))
        assert r0[0] == pytest.approx(1.0) and e_v[0] == pytest.approx(7.0)
    # turning only joint 7 (about the flange axis, on which the hand origin lies) by 0.3 rad: d_p = 0, d_R = 0.3
    q = q_star.copy()
    q[6] += 0.3
    s = phys(q, np.zeros(7), goal)
    assert FRANKA.reward_terms(s)[0][0] == pytest.approx(1 - 3 * math.sqrt(0.3**2 / 7))
    assert PARTIAL.reward_terms(s)[0][0] == pytest.approx(1 - 3 * 0.3 / math.pi)
    # every joint off by 0.1: e_q = 0.1, plus the hand's distance term
    q = q_star + 0.1
    d_p = np.linalg.norm(ps.panda_hand_pose(q[None])[0][0] - goal[0, 7:10])
    assert FRANKA.reward_terms(phys(q, np.zeros(7), goal))[0][0] == pytest.approx(1 - 3 * math.tanh(d_p / 0.8) - 0.3)


def test_franka_success_parts():
    goal = franka_goal(ps.PANDA_DEFAULT)
    q = ps.PANDA_DEFAULT.copy()
    q[6] += 0.25  # d_R = 0.25 > 0.20
    s = phys(
        np.stack([ps.PANDA_DEFAULT, ps.PANDA_DEFAULT, q]),
        [np.zeros(7), np.full(7, 0.1), np.zeros(7)],
        np.repeat(goal, 3, axis=0),
    )
    parts = FRANKA.step_outcome(s)[3]
    assert parts["P_pR"].tolist() == [True, True, False] and parts["P_v"].tolist() == [True, False, True]
    assert FRANKA.success(s).tolist() == [True, False, False]


def test_franka_targets_are_the_forward_kinematics_of_a_posture_in_the_limits():
    qpos, qvel, goal = FRANKA.sample_initial(np.random.default_rng(0), 200)
    assert np.all(qpos >= ps.PANDA_LIMITS[:, 0]) and np.all(qpos <= ps.PANDA_LIMITS[:, 1]) and np.all(qvel == 0)
    q_star = goal[:, :7]
    assert np.all(q_star > ps.PANDA_LIMITS[:, 0]) and np.all(q_star < ps.PANDA_LIMITS[:, 1])
    np.testing.assert_allclose(goal, franka_goal(q_star), atol=1e-12)
    # Full and Partial share the selection bank and the observation
    for a, b in zip(ps.start_bank(FRANKA, 8), ps.start_bank(PARTIAL, 8)):
        np.testing.assert_array_equal(a, b)
    s = phys(qpos[:3], qvel[:3], goal[:3])
    np.testing.assert_array_equal(FRANKA.observe(s, True), PARTIAL.observe(s, True))
    assert FRANKA.observe(s, True).shape == (3, 28) and FRANKA.observe(s, False).shape == (3, 21)


def test_franka_target_flag_is_checked_and_named():
    for task in ("cartpole", "quadcopter"):
        with pytest.raises(ConfigError, match="only for --task franka"):
            ps.resolve_config(ps.Args(task=task, franka_target="full"))
    with pytest.raises(ConfigError, match="unknown --franka-target 'half'"):
        ps.resolve_config(ps.Args(task="franka", franka_target="half"))
    full, partial = (ps.resolve_config(ps.Args(task="franka", franka_target=t)) for t in (None, "partial"))
    assert full["franka_target"] == "full" and ps.task_of(partial) is PARTIAL
    assert ps.default_run_name(partial).startswith("franka_partial__beta0__")
    assert "franka_target" not in ps.resolve_config(ps.Args(task="cartpole"))  # other tasks' names unchanged


@pytest.mark.parametrize("flags", [["--task", "quadcopter"], ["--task", "franka", "--franka-target", "partial"]])
def test_cli_smoke(flags, tmp_path):
    out = run_cli(*flags, "--runs-dir", str(tmp_path), *TINY)
    assert out.returncode == 0, out.stderr
    (run,) = os.listdir(tmp_path)
    cfg, summary = check_finished_run(tmp_path / run, iterations=2, steps_per_iteration=8 * 16)
    if "franka" in flags:
        assert cfg["franka_target"] == "partial" and run.startswith("franka_partial__")
        n, T = cfg["eval_bank_size"], FRANKA.episode_steps
        for e in (summary["final"], summary["best"]):  # C = P_pR and P_v: occupancy <= either part's
            assert e["occupancy"] <= min(e["P_pR"], e["P_v"])
            for part in ("P_pR", "P_v"):
                assert e[part] * n * T == pytest.approx(round(e[part] * n * T), abs=1e-6)
    else:
        assert "franka_target" not in cfg and "P_pR" not in summary["final"]


def test_cli_refuses_franka_target_for_another_task(tmp_path):
    out = run_cli("--task", "quadcopter", "--franka-target", "full", "--runs-dir", str(tmp_path / "r"), *TINY)
    assert out.returncode == 2 and "only for --task franka" in out.stderr.strip().splitlines()[-1]
    assert not os.path.exists(tmp_path / "r")


def rotation(axis, angle):
    quat, mat = axis_angle_quat(axis, angle), np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def test_franka_env_success_on_hand_built_states():
    # gravity off: at the default posture, at rest, holding it (action 0), the arm stays put; the targets are then
    # placed at known distances d_p, angles d_R from the hand (MuJoCo's own site pose) and the speeds are MuJoCo's
    env = ps.StabilizeVecEnv(FRANKA, 8, sim_threads=1)
    env.model.opt.gravity[:] = 0.0
    # (target offset (m), target rotation (rad), initial joint-1 speed)
    cases = [
        (0.0, 0.0, 0.0),
        (0.049, 0.0, 0.0),
        (0.051, 0.0, 0.0),
        (0.0, 0.19, 0.0),
        (0.0, 0.21, 0.0),
        (0.0, 0.0, 0.05),
        (0.0, 0.0, 0.5),
        (0.06, 0.0, 0.5),
    ]
    qpos = np.tile(ps.PANDA_DEFAULT, (8, 1))
    qvel = np.zeros((8, 7))
    qvel[:, 0] = [c[2] for c in cases]
    goal, speed = np.zeros((8, 14)), np.zeros(8)
    direction = np.array([0.6, 0.0, 0.8])  # a unit vector
    for i, (offset, angle, _) in enumerate(cases):  # the post-step pose by plain MuJoCo stepping
        d = mujoco.MjData(env.model)
        d.qpos[:], d.qvel[:] = qpos[i], qvel[i]
        for _ in range(env.substeps):
            mujoco.mj_step(env.model, d)
        mujoco.mj_kinematics(env.model, d)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (d.site_xmat[0].reshape(3, 3) @ rotation([1, 1, 0], angle)).ravel())
        goal[i] = np.concatenate([ps.PANDA_DEFAULT, d.site_xpos[0] + offset * direction, quat])
        speed[i] = np.linalg.norm(d.qvel)
    assert speed[5] < 0.2 and speed[6] > 0.3 and speed[7] > 0.3 and speed[:5].max() < 1e-12
    env.reset_to(qpos, qvel, goal)
    _, _, _, _, info = env.step(np.zeros((8, 7)))
    assert info["success_parts"]["P_pR"].tolist() == [True, True, False, True, False, True, True, False]
    assert info["success_parts"]["P_v"].tolist() == [True] * 6 + [False, False]
    assert info["success"].tolist() == [True, True, False, True, False, True, False, False]


# --- the per-dof speed clamps applied after every control step (PhysX-style max joint velocity) ---
@pytest.mark.parametrize(
    "task,qpos,qvel,action,limit,clamped",
    [
        # quadcopter: 10 m/s per linear component (world frame), 40 rad/s per body-rate component
        (
            QUAD,
            [0, 0, 1, 1, 0, 0, 0],
            [15, -3, 12, 1, -50, 45],
            [2 / 1.9 - 1, 0, 0, 0],
            [10.0] * 3 + [40.0] * 3,
            [True, False, True, False, True, True],
        ),
        # Franka: franka_ros joint speed limits 2.175 rad/s (joints 1-4), 2.61 rad/s (5-7)
        (
            FRANKA,
            ps.PANDA_DEFAULT,
            [3, -3, 3, -3, 4, -4, 4],
            [0.3] * 7,
            [2.175] * 4 + [2.61] * 3,
            [True, False, True, False, True, False, True],
        ),
    ],
)
def test_speed_clamps_per_dof(task, qpos, qvel, action, limit, clamped):
    np.testing.assert_array_equal(task.speed_limit, limit)
    env = ps.StabilizeVecEnv(task, 1, sim_threads=1)
    goal = np.zeros((1, task.goal_dim))
    env.reset_to(np.array([qpos], float), np.array([qvel], float), goal)
    env.step(np.array([action]))
    after = env.state[0, 1 + env.model.nq :]
    free = stepped_by_hand(env, qpos, qvel, action)  # the same step without the clamp
    assert (np.abs(free) > limit).tolist() == clamped
    np.testing.assert_array_equal(after[clamped], np.sign(free[clamped]) * np.array(limit)[clamped])
    np.testing.assert_allclose(after[~np.array(clamped)], free[~np.array(clamped)], rtol=1e-12)
