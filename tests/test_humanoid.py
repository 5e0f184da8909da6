"""The Humanoid row of ppo_stabilize.py: the MJCF (21 actuated joints, Isaac Lab's gears), the standing reward on
hand-set poses against hand-computed values, e_v, the success predicate, falls (terminal reward and evaluation),
and CLI smoke tests of the CPU preset and of the paper preset's first iteration."""

import json
import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest
import torch
from test_ppo_stabilize import check_finished_run
from tiny import tiny_run_flags

import ppo_stabilize as ps
from stabilize_utils import ASSETS
from stabilize_utils.arrays import PhysState

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

HUMANOID = ps.TASKS["humanoid"]
MODEL = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, "humanoid.xml"))
# Isaac Lab's joint_gears, in our joint order (Isaac Lab's humanoid, docs/tasks.md): waist z/y, pelvis, then per
# leg hip x, z, y, knee, ankle y, x, then per arm shoulder 1, 2, elbow
GEARS = [67.5, 67.5, 67.5] + [45, 45, 135, 90, 22.5, 22.5] * 2 + [67.5, 67.5, 45] * 2


def standing(n=1):
    qpos = np.zeros((n, MODEL.nq))
    qpos[:, 2], qpos[:, 3] = 1.253, 1.0
    return qpos


def phys(qpos, qvel=None, goal=(0.0, 0.0), ctrl=None):
    qpos = np.atleast_2d(qpos)
    n = len(qpos)
    qvel = np.zeros((n, MODEL.nv)) if qvel is None else np.atleast_2d(qvel)
    ctrl = np.zeros((n, MODEL.nu)) if ctrl is None else np.atleast_2d(ctrl)
    return PhysState(qpos, qvel, np.zeros((n, 0)), np.tile(np.asarray(goal, float), (n, 1)), ctrl)


def sigma(x):
    return 1.0 / (1.0 + math.exp(-x))


def huber(x):
    return math.sqrt(1.0 + x * x) - 1.0


def joint_index(name):
    return MODEL.jnt_qposadr[mujoco.mj_name2id(MODEL, mujoco.mjtObj.mjOBJ_JOINT, name)]


# --- model ---
def test_mjcf_has_isaac_lab_21_joints_and_gears():
    assert (MODEL.nq, MODEL.nv, MODEL.nu) == (28, 27, 21)
    # one motor per hinge, in qpos order (qpos[7 + j] is actuated by actuator j)
    assert [MODEL.jnt_qposadr[MODEL.actuator_trnid[a, 0]] for a in range(21)] == list(range(7, 28))
    np.testing.assert_allclose(MODEL.actuator_gear[:, 0], GEARS)
    np.testing.assert_allclose(MODEL.actuator_ctrlrange, np.tile([-1.0, 1.0], (21, 1)))
    assert 35.0 < MODEL.body_subtreemass[1] < 45.0  # the classic MuJoCo humanoid's ~40 kg


def test_calibrated_standing_height_puts_the_feet_on_the_floor():
    data = mujoco.MjData(MODEL)
    data.qpos[:] = HUMANOID.sample_initial(np.random.default_rng(0), 1)[0][0]
    assert data.qpos[2] == pytest.approx(1.253, abs=1e-9)  # hand value from the MJCF: 1.3 - 0.047
    mujoco.mj_forward(MODEL, data)
    feet = [mujoco.mj_name2id(MODEL, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("right_foot", "left_foot")]
    contacts = {int(data.contact[i].geom[1]) for i in range(data.ncon)} | {
        int(data.contact[i].geom[0]) for i in range(data.ncon)
    }
    assert set(feet) <= contacts and data.ncon == 8  # two flat boxes, four corners each, nothing else touching
    assert np.abs(data.contact.dist).max() < 1e-9


# --- reward (Table 1) on hand-set poses ---
def test_standing_reward_at_the_target_hand_value():
    # upright, q = 0, at rest, on the target: b = 1 and alpha tanh(0) = 0, so r0 = alive 2 + up 0.1 + 0 heading
    # (faded out by b) - 0 action cost - 0 joints at limit + 2 sigma(0.35 / 0.04) - 3 e_stand(= 0)
    r0, e_v = HUMANOID.reward_terms(phys(standing(), goal=(0.0, 0.0)))
    assert r0[0] == pytest.approx(2.1 + 2.0 * sigma(0.35 / 0.04), abs=1e-12)
    assert e_v[0] == 0.0


def test_reward_on_a_tilted_bent_pose_in_the_braking_zone_hand_value():
    tilt, knee = 0.3, -0.3
    qpos = standing()
    qpos[0, 3:7] = [math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0]  # rolled 0.3 rad about x, facing +x
    qpos[0, joint_index("right_knee")] = knee
    ctrl = np.full((1, 21), 0.5)
    d = 0.45  # target straight ahead: b = (0.55 - 0.45) / 0.2 = 0.5, heading_proj = 1
    r0, _ = HUMANOID.reward_terms(phys(qpos, goal=(d, 0.0), ctrl=ctrl))
    b = 0.5
    e_stand = (huber(tilt / 0.3) + huber(0.0) + huber(0.3 / 21 / 0.3) + huber(0.3 / 0.8)) / 4
    expected = (
        2.0
        + 0.1 * (math.cos(tilt) > 0.93)
        + (1 - b) * 0.5
        - 0.01 * 21 * 0.25
        - 0
        - (2.0 - b) * math.tanh(d)
        + 2.0 * sigma((0.35 - d) / 0.04)
        - 3.0 * b * e_stand
    )
    assert r0[0] == pytest.approx(expected, abs=1e-12)


def test_far_facing_away_and_joint_limits_hand_value():
    qpos = standing()
    qpos[0, joint_index("right_knee")] = math.radians(5.0)  # at its upper limit: scaled position 1 > 0.98
    qpos[0, joint_index("left_hip_y")] = math.radians(20.0)  # at its upper limit
    qpos[0, joint_index("right_hip_y")] = math.radians(-110.0)  # lower limit: not counted (one-sided, Isaac Lab)
    d = 2.0  # target behind: heading_proj = -1, b = 0, alpha = 2
    r0, _ = HUMANOID.reward_terms(phys(qpos, goal=(-d, 0.0)))
    expected = 2.0 + 0.1 + 0.5 * (-1 / 0.8) - 2 - 2.0 * math.tanh(d) + 2.0 * sigma((0.35 - d) / 0.04)
    assert r0[0] == pytest.approx(expected, abs=1e-12)


def test_velocity_error_hand_value():
    qvel = np.zeros(27)
    qvel[:3] = [1.0, 2.0, 0.0]  # ||v_root||^2 = 5
    qvel[3:6] = [4.0, 0.0, 0.0]  # ||0.25 omega||^2 = 1
    qvel[6:] = 10.0  # sum (0.1 qdot)^2 = 21
    _, e_v = HUMANOID.reward_terms(phys(standing(), qvel))
    assert e_v[0] == pytest.approx(27.0)


def test_reward_has_no_velocity_dependence():
    rng = np.random.default_rng(1)
    qpos = standing(4)
    qpos[:, 7:] = rng.uniform(-0.3, 0.3, (4, 21))
    r0_still, _ = HUMANOID.reward_terms(phys(qpos, goal=(0.4, 0.2)))
    r0_moving, _ = HUMANOID.reward_terms(phys(qpos, rng.normal(size=(4, 27)) * 3, goal=(0.4, 0.2)))
    np.testing.assert_array_equal(r0_still, r0_moving)


# --- success (Table 4) ---
@pytest.mark.parametrize(
    "goal, v, omega, inside",
    [
        ((0.3, 0.1), 0.3, 0.7, True),  # d = 0.316 < 0.35
        ((0.36, 0.0), 0.0, 0.0, False),  # too far
        ((0.1, 0.0), 0.36, 0.0, False),  # ||v_root|| too large
        ((0.1, 0.0), 0.0, 0.76, False),  # ||omega_root|| too large
    ],
)
def test_success_predicate(goal, v, omega, inside):
    qvel = np.zeros(27)
    qvel[0], qvel[5] = v, omega
    qvel[6:] = 5.0  # joint speeds are not in the predicate
    assert bool(HUMANOID.success(phys(standing(), qvel, goal))[0]) is inside


# --- observation ---
def test_observation_dims_and_no_velocity_drops_exactly_the_velocities():
    full = ps.StabilizeVecEnv(HUMANOID, 3, "full", sim_threads=1)
    blind = ps.StabilizeVecEnv(HUMANOID, 3, "no-velocity", sim_threads=1)
    full.reset(seed=0)
    for _ in range(5):
        full.step(np.random.default_rng(0).uniform(-1, 1, (3, 21)))
    s = full.physics_state()
    o_full, o_blind = HUMANOID.observe(s, True), HUMANOID.observe(s, False)
    assert o_full.shape == (3, 57) and o_blind.shape == (3, 30)
    assert blind.single_observation_space.shape == (30,)
    velocity_columns = list(range(1, 7)) + list(range(36, 57))
    np.testing.assert_array_equal(np.delete(o_full, velocity_columns, axis=1), o_blind)
    moved = s._replace(qvel=s.qvel + 1.0)
    np.testing.assert_array_equal(HUMANOID.observe(moved, False), o_blind)
    full.close(), blind.close()


# --- falls ---
def test_fall_terminates_with_the_fall_reward():
    env = ps.StabilizeVecEnv(HUMANOID, 2, sim_threads=1, gamma=0.99)
    env.reset(seed=0)
    qpos = standing(2)
    qpos[0, 2] = 0.5  # torso below 0.8 m: fallen (it keeps falling during the step)
    env.reset_to(qpos, np.zeros((2, 27)), np.array([[1.0, 0.0], [1.0, 0.0]]))
    _, reward, terminated, truncated, info = env.step(np.zeros((2, 21)))
    assert terminated.tolist() == [True, False] and not truncated.any()
    assert reward[0] == pytest.approx(-2.0 / (1.0 - 0.99))  # -200: the alive bonus lost for ever, once more
    assert reward[1] == pytest.approx(info["r0"][1])
    assert env.state[0, 3] == pytest.approx(1.253)  # autoreset to the standing start
    env.close()


class ZeroPolicy(torch.nn.Module):
    def policy_mean(self, obs):
        return torch.zeros(obs.shape[0], 21)


def test_evaluation_counts_a_fallen_trajectory_outside_after_the_fall():
    # a passive humanoid standing on its target is inside the set until it topples and falls; the env then
    # autoresets it to the standing start (inside again), which evaluation must not count
    env = ps.StabilizeVecEnv(HUMANOID, 2, sim_threads=1)
    bank = (standing(2), np.zeros((2, 27)), np.zeros((2, 2)))
    metrics = ps.evaluate(ZeroPolicy(), env, bank, "cpu", None)
    assert metrics["fell"] == 2 and metrics["success_rate"] == 1.0
    # the same trajectories replayed by hand up to and including each one's falling step (its C still counts);
    # after that nothing counts: eq. 7 then gives dwell and occupancy exactly
    env.reset_to(*bank)
    inside, fallen = [[], []], [False, False]
    for _ in range(HUMANOID.episode_steps):
        _, _, terminated, _, info = env.step(np.zeros((2, 21)))
        for i in range(2):
            if not fallen[i]:
                inside[i].append(bool(info["success"][i]))
                fallen[i] = bool(terminated[i])
    assert all(fallen) and 0 < len(inside[0]) < HUMANOID.episode_steps

    def longest_run(flags):
        best = run = 0
        for flag in flags:
            run = run + 1 if flag else 0
            best = max(best, run)
        return best

    assert longest_run(inside[0]) > 0
    assert metrics["dwell"] == pytest.approx(env.dt * np.mean([longest_run(c) for c in inside]), abs=1e-12)
    assert metrics["occupancy"] == pytest.approx(sum(map(sum, inside)) / (2 * HUMANOID.episode_steps), abs=1e-12)
    env.close()


# --- CLI ---
def run_cli(*args):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *args], capture_output=True, text=True, timeout=600
    )


def test_cli_smoke_cpu_preset(tmp_path):
    out = run_cli(
        "--task",
        "humanoid",
        *tiny_run_flags(),
        "--runs-dir",
        str(tmp_path),
    )
    assert out.returncode == 0, out.stderr
    (run_dir,) = tmp_path.iterdir()
    cfg, summary = check_finished_run(run_dir, iterations=2, steps_per_iteration=8 * 16)
    assert summary["task"] == "humanoid" and "fell" in summary["final"]
    assert cfg["action_clip"] == 1.0 and cfg["eval_bank_size"] == 4


def test_paper_preset_first_iteration_with_fewer_envs(tmp_path):
    # Tables 5-6, humanoid column, at 16 envs x 600 steps for one iteration: the configuration a GPU node runs
    out = run_cli(
        "--task",
        "humanoid",
        "--preset",
        "paper",
        "--num-envs",
        "16",
        "--iterations",
        "1",
        "--eval-bank-size",
        "4",
        "--no-progress",
        "--sim-threads",
        "1",
        "--torch-threads",
        "1",
        "--runs-dir",
        str(tmp_path),
    )
    assert out.returncode == 0, out.stderr
    (run_dir,) = tmp_path.iterdir()
    cfg = json.loads((run_dir / "config.json").read_text())
    expected = dict(
        num_steps=600,
        hidden=[400, 200, 100],
        activation="elu",
        learning_rate=1e-4,
        desired_kl=0.008,
        init_std=1.0,
        entropy_coef=0.0,
        action_clip=1.0,
        checkpoint_interval=150,
        epochs=5,
        minibatches=4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_param=0.2,
    )
    assert {k: cfg[k] for k in expected} == expected
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["env_steps"] == 16 * 600 and summary["final"] is not None
    with open(run_dir / "metrics.csv") as f:
        rows = f.read().strip().splitlines()
    assert len(rows) == 2  # header + iteration 0


def test_noise_probe_smoke(tmp_path):
    # analysis/humanoid_noise_probe.py: scale 0 must reproduce the run's own deterministic evaluation
    runs = tmp_path / "runs"
    out = run_cli(
        "--task",
        "humanoid",
        *tiny_run_flags(num_envs=4, num_steps=8, iterations=1),
        "--runs-dir",
        str(runs),
    )
    assert out.returncode == 0, out.stderr
    (run_dir,) = runs.iterdir()
    probe = subprocess.run(
        [
            sys.executable,
            os.path.join(ROOT, "analysis", "humanoid_noise_probe.py"),
            "--run",
            str(run_dir),
            "--scales",
            "0",
            "1",
            "--out-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert probe.returncode == 0, probe.stderr
    (record_file,) = tmp_path.glob("noise_probe_*.json")
    records = json.loads(record_file.read_text())["records"]
    final = json.loads((run_dir / "summary.json").read_text())["final"]
    assert [r["scale"] for r in records] == [0.0, 1.0]
    for key in ("success_rate", "dwell", "occupancy", "fell"):
        assert records[0][key] == final[key]
