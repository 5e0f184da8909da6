"""Tests of ppo_stabilize.py: formulas against hand values, metrics on synthetic trajectories, PPO pieces against
plain-loop references, the environment (speed clamps, --speed-limit and --cart-damping physics, the randomized
episode clock), the CLI (smoke per task, bad input, resume after a kill or from an older checkpoint, the best
evaluation, reproducibility)."""

import copy
import csv
import dataclasses
import fcntl
import glob
import hashlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import mujoco
import numpy as np
import pytest
import torch
from tiny import tiny_run_flags

import ppo_stabilize as ps
from stabilize_utils import ASSETS
from stabilize_utils.arrays import PhysState
from stabilize_utils.cli import ConfigError, check_choices, check_ranges, parse_cli
from stabilize_utils.run_folder import set_aside_summary, truncate_log
from stabilize_utils.run_log import RunLog
from stabilize_utils.statistics import is_better_evaluation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLANAR = ["acrobot", "pendubot", "cartpole", "double_cartpole"]
TINY = tiny_run_flags()


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def check_finished_run(run_dir, iterations, steps_per_iteration, interval=1):
    """What a finished run folder must hold, checked against each other: one metrics row per iteration with the
    env-step count, an evaluation at every checkpoint, summary final = the last evaluation and best = the one
    is_better_evaluation picks, eq. 7's metrics consistent with a bank of cfg's size, and the final checkpoint's policy
    re-evaluated here reproducing the logged evaluation. Returns (config, summary)."""
    run_dir = str(run_dir)
    cfg = json.load(open(os.path.join(run_dir, "config.json")))
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames == ps.METRIC_FIELDS
    assert [int(r["iteration"]) for r in rows] == list(range(iterations))
    assert [int(r["env_steps"]) for r in rows] == [steps_per_iteration * (i + 1) for i in range(iterations)]
    evals = [json.loads(line) for line in open(os.path.join(run_dir, "eval.jsonl"))]
    checkpoints = [i for i in range(iterations) if i % interval == 0 or i == iterations - 1]
    assert [e["iteration"] for e in evals] == checkpoints
    assert [e["env_steps"] for e in evals] == [steps_per_iteration * (i + 1) for i in checkpoints]
    assert sorted(os.listdir(os.path.join(run_dir, "checkpoints"))) == sorted(
        ["best.pt"] + [f"model_{i}.pt" for i in checkpoints]
    )
    summary = json.load(open(os.path.join(run_dir, "summary.json")))
    assert summary["iterations"] == iterations and summary["env_steps"] == steps_per_iteration * iterations
    best = None
    for e in evals:
        best = e if is_better_evaluation(e, best) else best
    assert summary["final"] == evals[-1] and summary["best"] == best
    task = ps.task_of(cfg)
    n, dt = cfg["eval_bank_size"], 1.0 / task.control_hz
    for e in evals:  # whole trajectories of an n-state bank: counts are integers; eq. 7's metrics bound each other
        for value, unit in (
            (e["success_rate"], 1.0 / n),
            (e["dwell"], dt / n),
            (e["occupancy"], 1.0 / (n * task.episode_steps)),
        ):
            assert value / unit == pytest.approx(round(value / unit), abs=1e-6)
        assert (e["dwell"] > 0) == (e["success_rate"] > 0) and e["occupancy"] <= e["success_rate"]
        assert e["dwell"] <= e["occupancy"] * task.episode_steps * dt + 1e-9
    best_ckpt = torch.load(os.path.join(run_dir, "checkpoints", "best.pt"), weights_only=False)
    assert best_ckpt["iteration"] == best["iteration"]
    ckpt = torch.load(os.path.join(run_dir, "checkpoints", f"model_{iterations - 1}.pt"), weights_only=False)
    env = ps.StabilizeVecEnv(task, n, cfg["obs"], cfg["beta"], cfg["velocity_cap"], sim_threads=1, gamma=cfg["gamma"])
    agent = ps.Agent(
        env.single_observation_space.shape[0],
        env.single_action_space.shape[0],
        tuple(cfg["hidden"]),
        cfg["activation"],
        cfg["init_std"],
    )
    agent.load_state_dict(ckpt["agent"])
    again = ps.evaluate(agent.eval(), env, ps.start_bank(task, n), "cpu", cfg["action_clip"])
    env.close()
    assert again == {k: v for k, v in summary["final"].items() if k not in ("iteration", "env_steps", "wall_s")}
    return cfg, summary


def state(task, qpos, qvel):
    qpos, qvel = np.atleast_2d(np.asarray(qpos, float)), np.atleast_2d(np.asarray(qvel, float))
    return PhysState(qpos, qvel, np.zeros((len(qpos), 0)), np.zeros((len(qpos), ps.TASKS[task].goal_dim)))


# --- Table 1: rewards and velocity errors against hand-computed values ---
def test_acrobot_reward_hanging_down_is_minus_11():
    r0, e_v = ps.TASKS["acrobot"].reward_terms(state("acrobot", [math.pi, 0.0], [0.0, 0.0]))
    assert r0[0] == pytest.approx(1 - 3 * (2 + 2))  # theta1 = pi, theta2a = pi + 0
    assert e_v[0] == 0.0


def test_pendubot_reward_uses_absolute_second_angle():
    # theta1 = pi/2, theta2 = -pi/2 -> theta2a = 0: r0 = 1 - 3 * (1 - cos(pi/2) + 1 - cos 0) = -2
    r0, e_v = ps.TASKS["pendubot"].reward_terms(state("pendubot", [math.pi / 2, -math.pi / 2], [1.0, -2.0]))
    assert r0[0] == pytest.approx(-2.0)
    assert e_v[0] == pytest.approx(1.0 + 4.0)


def test_cartpole_and_double_cartpole_rewards():
    r0, e_v = ps.TASKS["cartpole"].reward_terms(state("cartpole", [1.5, math.pi / 3], [0.5, -1.0]))
    assert r0[0] == pytest.approx(1 - 3 * (1 - 0.5))  # cart position does not enter r0
    assert e_v[0] == pytest.approx(0.25 + 1.0)
    r0, e_v = ps.TASKS["double_cartpole"].reward_terms(state("double_cartpole", [0.3, 0.0, math.pi], [1, 2, 3]))
    assert r0[0] == pytest.approx(2 - 3 * (0 + 2))  # theta1 = 0, theta2a = pi
    assert e_v[0] == pytest.approx(1 + 4 + 9)


def test_env_reward_is_r0_minus_beta_times_capped_e_v():
    task = ps.TASKS["pendubot"]
    qpos, qvel = np.array([[0.1, 0.2], [3.0, 0.0]]), np.array([[3.0, 1.0], [0.1, 0.1]])
    env = ps.StabilizeVecEnv(task, 2, beta=2.0, velocity_cap=4.0, sim_threads=1)
    env.reset_to(qpos, qvel, np.zeros((2, 0)))
    _, reward, _, _, info = env.step(np.zeros((2, 1)))
    expected = info["r0"] - 2.0 * np.minimum(info["e_v"], 4.0)
    assert info["e_v"][0] > 4.0 > info["e_v"][1]  # one capped, one not
    np.testing.assert_allclose(reward, expected, rtol=1e-6)
    env_raw = ps.StabilizeVecEnv(task, 2, beta=2.0, sim_threads=1)
    env_raw.reset_to(qpos, qvel, np.zeros((2, 0)))
    _, reward_raw, _, _, info_raw = env_raw.step(np.zeros((2, 1)))
    np.testing.assert_allclose(reward_raw, info_raw["r0"] - 2.0 * info_raw["e_v"], rtol=1e-6)


@pytest.mark.parametrize("as_array", [np.asarray, torch.tensor])  # the C backend's arrays and the warp backend's
def test_shaped_reward_by_hand_on_both_array_kinds(as_array):
    # r_beta,c = r0 - beta * min(e_v, c) (eq. 3); a fall pays fall_reward_rate / (1 - gamma): humanoid -2 / 0.01
    r0, e_v, fell = as_array([1.0, 0.5, 2.0]), as_array([3.0, 10.0, 10.0]), as_array([False, False, True])
    raw = ps.TASKS["pendubot"].shaped_reward(r0, e_v, fell, 0.5, None, 0.99)
    capped = ps.TASKS["pendubot"].shaped_reward(r0, e_v, fell, 0.5, 4.0, 0.99)
    humanoid = ps.TASKS["humanoid"].shaped_reward(r0, e_v, fell, 0.5, 4.0, 0.99)
    assert np.asarray(raw).tolist() == [-0.5, -4.5, -3.0]  # no termination: a fall flag changes nothing
    assert np.asarray(capped).tolist() == [-0.5, -1.5, 0.0]
    assert np.asarray(humanoid)[:2].tolist() == [-0.5, -1.5]
    assert float(humanoid[2]) == pytest.approx(-200.0)
    assert type(raw) is type(r0) and type(humanoid) is type(r0)


# --- Table 4: success predicates ---
@pytest.mark.parametrize(
    "task,qpos,qvel,inside",
    [
        ("acrobot", [0.1, 0.04], [0.4, -0.4], True),
        ("acrobot", [0.1, 0.06], [0.0, 0.0], False),  # theta2a = 0.16
        ("acrobot", [0.0, 0.0], [0.0, 0.6], False),
        ("acrobot", [2 * math.pi + 0.1, 0.0], [0.0, 0.0], True),  # wrapped angle
        ("pendubot", [-0.14, 0.0], [-0.49, 0.49], True),
        ("cartpole", [2.0, 0.1], [0.4, 0.4], True),  # cart position does not matter
        ("cartpole", [0.0, 0.1], [0.6, 0.0], False),  # cart speed does
        ("double_cartpole", [0.0, 0.1, -0.2], [0.1, 0.1, 0.1], True),  # theta2a = -0.1
        ("double_cartpole", [0.0, 0.1, 0.1], [0.1, 0.1, 0.1], False),  # theta2a = 0.2
        ("acrobot", [0.0, 0.15], [0.0, 0.0], False),  # strict: theta2a = 0.15 is outside
        ("acrobot", [0.0, 0.0], [0.0, 0.5], False),  # strict speed bound
        ("pendubot", [0.0, 0.0], [0.1, 0.51], False),  # fast second link
        ("pendubot", [-2 * math.pi + 0.05, 0.0], [0.0, 0.0], True),  # wrap near -2 pi
        ("pendubot", [math.pi, 0.0], [0.0, 0.0], False),  # hanging down
        ("double_cartpole", [0.0, 0.0, 0.0], [0.6, 0.0, 0.0], False),  # cart speed
        ("double_cartpole", [0.0, 0.0, 0.0], [0.0, 0.0, -0.6], False),  # second link speed
    ],
)
def test_success_predicates(task, qpos, qvel, inside):
    assert bool(ps.TASKS[task].success(state(task, qpos, qvel))[0]) is inside


# --- eq. 7: success rate, dwell, occupancy on synthetic trajectories ---
def test_success_metrics_synthetic():
    C = np.array(
        [
            [0, 1, 1, 0, 1, 1, 1, 0],  # gaps: longest run 3
            [1, 1, 0, 0, 0, 0, 1, 1],  # runs at both edges: 2
            [1, 1, 1, 1, 1, 1, 1, 1],  # all inside: 8
            [0, 0, 0, 0, 0, 0, 0, 0],  # never: 0
        ],
        dtype=bool,
    ).T  # [T, N]
    m = ps.success_metrics(C, dt=0.5)
    assert m["success_rate"] == pytest.approx(3 / 4)
    assert m["dwell"] == pytest.approx(0.5 * (3 + 2 + 8 + 0) / 4)
    assert m["occupancy"] == pytest.approx((5 + 4 + 8) / 32)


# --- PPO pieces ---
def test_gae_with_time_outs_matches_plain_loop():
    rng = np.random.default_rng(0)
    T, N, gamma, lam = 7, 3, 0.9, 0.8
    r, v = rng.normal(size=(T, N)), rng.normal(size=(T, N))
    d = np.zeros((T, N))
    d[2, 0] = d[5, 1] = d[6, 2] = 1.0
    last = rng.normal(size=N)
    ref_adv = np.zeros((T, N))
    for n in range(N):  # plain per-env loop, written from the textbook recursion
        gae = 0.0
        for t in reversed(range(T)):
            nv = last[n] if t == T - 1 else v[t + 1, n]
            delta = r[t, n] + gamma * nv * (1 - d[t, n]) - v[t, n]
            gae = delta + gamma * lam * (1 - d[t, n]) * gae
            ref_adv[t, n] = gae
    ret, adv = ps.compute_gae(*(torch.tensor(x) for x in (r, v, d, last)), gamma, lam)
    np.testing.assert_allclose(adv.numpy(), ref_adv, rtol=1e-10)
    np.testing.assert_allclose(ret.numpy(), ref_adv + v, rtol=1e-10)


def test_time_out_bootstrap():
    # only time-out steps get + gamma * V(s_t) (docs/rsl_rl_semantics.md §14); the done then cuts GAE, so the target
    # is r + gamma V(s_t)
    r, v, time_out = torch.tensor([[1.0, 1.0]]), torch.tensor([[5.0, 5.0]]), torch.tensor([[1.0, 0.0]])
    boot = ps.bootstrap_time_outs(r, v, time_out, 0.99)
    assert boot.tolist() == [[pytest.approx(1.0 + 0.99 * 5.0), 1.0]]
    ret, _ = ps.compute_gae(boot, v, torch.tensor([[1.0, 0.0]]), torch.tensor([100.0, 100.0]), 0.99, 0.95)
    assert ret[0, 0].item() == pytest.approx(1.0 + 0.99 * 5.0)
    assert ret[0, 1].item() == pytest.approx(1.0 + 0.99 * 100.0)  # not done: bootstraps from the next value


def test_adaptive_kl_schedule():
    assert ps.adaptive_lr(1e-3, 0.05, 0.01) == pytest.approx(1e-3 / 1.5)
    assert ps.adaptive_lr(1e-3, 0.001, 0.01) == pytest.approx(1.5e-3)
    assert ps.adaptive_lr(1e-3, 0.01, 0.01) == 1e-3
    assert ps.adaptive_lr(1e-3, 0.0, 0.01) == 1e-3  # kl == 0 leaves the rate alone
    assert ps.adaptive_lr(1e-5, 1.0, 0.01) == 1e-5  # floor
    assert ps.adaptive_lr(1e-2, 0.0001, 0.01) == 1e-2  # ceiling


def test_normalizer_matches_numpy():
    rng = np.random.default_rng(1)
    norm = ps.EmpiricalNormalization(3)
    chunks = [rng.normal(loc=[1, -2, 5], scale=[0.5, 3, 1], size=(n, 3)) for n in (10, 37, 5, 100)]
    for c in chunks:
        norm.update(torch.tensor(c, dtype=torch.float64).float())
    allx = np.concatenate(chunks)
    np.testing.assert_allclose(norm.mean.numpy(), allx.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), allx.var(0), rtol=1e-4)
    x = torch.tensor(allx[:4]).float()
    np.testing.assert_allclose(norm(x).numpy(), (allx[:4] - allx.mean(0)) / (allx.std(0) + 0.01), rtol=1e-4, atol=1e-5)


def test_ppo_update_reduces_value_loss_and_keeps_shapes():
    torch.manual_seed(0)
    agent = ps.Agent(4, 1, (16,), "elu", 0.7)
    opt = torch.optim.Adam(agent.parameters(), lr=1e-3)
    n = 256
    obs = torch.randn(n, 4)
    with torch.no_grad():
        mean = agent.policy_mean(obs)
        dist = torch.distributions.Normal(mean, agent.action_std(mean))
        act = dist.sample()
        batch = dict(
            obs=obs,
            actions=act,
            mu=dist.mean,
            sigma=dist.stddev,
            log_prob=dist.log_prob(act).sum(-1),
            values=agent.value(obs),
            returns=obs[:, 0] * 2,
            advantages=torch.randn(n),
        )
    cfg = dict(
        minibatches=4,
        epochs=5,
        clip_param=0.2,
        desired_kl=0.01,
        value_loss_coef=1.0,
        entropy_coef=0.0,
        max_grad_norm=1.0,
    )
    before = ((agent.value(obs) - batch["returns"]) ** 2).mean().item()
    for _ in range(60):
        batch["values"] = agent.value(obs).detach()
        lr, stats = ps.ppo_update(agent, opt, batch, cfg, 1e-3, torch.Generator().manual_seed(0))
    after = ((agent.value(obs) - batch["returns"]) ** 2).mean().item()
    assert after < 0.5 * before
    assert set(stats) == {"policy_loss", "value_loss", "entropy", "kl", "clip_fraction"}


def _ppo_batch(agent, n=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.randn(n, 4, generator=g)
    with torch.no_grad():
        mean = agent.policy_mean(obs)
        dist = torch.distributions.Normal(mean, agent.action_std(mean))
        act = dist.mean + dist.stddev * torch.randn(n, 2, generator=g)
        values = agent.value(obs)
        return dict(
            obs=obs,
            actions=act,
            mu=dist.mean,
            sigma=dist.stddev,
            log_prob=dist.log_prob(act).sum(-1),
            values=values + 0.3 * torch.randn(n, generator=g),  # old values differ: value clip active
            returns=values + 2.0 * torch.randn(n, generator=g),
            advantages=torch.randn(n, generator=g),
        )


def test_ppo_update_step_matches_hand_written_loss():
    # one epoch, one minibatch, plain SGD: the parameter change must be -lr * grad of the loss written from the
    # formulas (Gaussian log-density by hand, ratio clip, value clip with the same eps, entropy bonus)
    torch.manual_seed(0)
    agent = ps.Agent(4, 2, (8,), "tanh", 0.7)
    batch = _ppo_batch(agent)
    with torch.no_grad():  # a policy step away from the rollout policy, so the ratio clip is active
        for p in agent.actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    ref = copy.deepcopy(agent)
    cfg = dict(
        minibatches=1,
        epochs=1,
        clip_param=0.2,
        desired_kl=None,
        value_loss_coef=0.7,
        entropy_coef=0.05,
        max_grad_norm=1e9,
    )
    lr = 0.05
    ps.ppo_update(agent, torch.optim.SGD(agent.parameters(), lr=lr), batch, cfg, lr, torch.Generator())
    mu = ref.actor(ref.normalizer(batch["obs"]))
    sigma = ref.std
    log_prob = (-0.5 * ((batch["actions"] - mu) / sigma) ** 2 - torch.log(sigma) - 0.5 * math.log(2 * math.pi)).sum(-1)
    entropy = (0.5 + 0.5 * math.log(2 * math.pi) + torch.log(sigma)).sum() * torch.ones(len(mu))
    ratio = torch.exp(log_prob - batch["log_prob"])
    adv = batch["advantages"]
    clipped_ratio = torch.where(ratio > 1.2, torch.tensor(1.2), torch.where(ratio < 0.8, torch.tensor(0.8), ratio))
    assert ((ratio - 1).abs() > 0.2).any()
    surrogate = torch.maximum(-adv * ratio, -adv * clipped_ratio).mean()
    v = ref.critic(ref.normalizer(batch["obs"])).squeeze(-1)
    v_old, ret = batch["values"], batch["returns"]
    v_clip = v_old + torch.where(
        v - v_old > 0.2, torch.tensor(0.2), torch.where(v - v_old < -0.2, torch.tensor(-0.2), v - v_old)
    )
    value_loss = torch.maximum((v - ret) ** 2, (v_clip - ret) ** 2).mean()
    loss = surrogate + 0.7 * value_loss - 0.05 * entropy.mean()
    loss.backward()
    for (name, p_new), p_ref in zip(agent.named_parameters(), ref.parameters()):
        np.testing.assert_allclose(
            (p_new - p_ref).detach().numpy(), (-lr * p_ref.grad).numpy(), rtol=1e-4, atol=1e-7, err_msg=name
        )


def test_ppo_update_clips_actor_and_critic_gradients_separately():
    torch.manual_seed(1)
    agent = ps.Agent(4, 2, (8,), "tanh", 0.7)
    batch = _ppo_batch(agent, seed=1)
    batch["returns"] = batch["returns"] * 1000  # huge critic gradient
    before = copy.deepcopy(agent)
    cfg = dict(
        minibatches=1,
        epochs=1,
        clip_param=0.2,
        desired_kl=None,
        value_loss_coef=1.0,
        entropy_coef=0.0,
        max_grad_norm=0.01,
    )
    ps.ppo_update(agent, torch.optim.SGD(agent.parameters(), lr=1.0), batch, cfg, 1.0, torch.Generator())

    def step_norm(params_new, params_old):
        return torch.sqrt(sum(((a - b) ** 2).sum() for a, b in zip(params_new, params_old))).item()

    # each group's step is its own clipped gradient: norm 0.01 for both (a joint clip would starve the actor)
    assert step_norm(agent.critic.parameters(), before.critic.parameters()) == pytest.approx(0.01, rel=1e-3)
    assert step_norm(agent.actor_parameters(), before.actor_parameters()) == pytest.approx(0.01, rel=1e-3)


def test_ppo_update_adapts_learning_rate_every_minibatch():
    torch.manual_seed(2)
    agent = ps.Agent(4, 2, (8,), "tanh", 0.7)
    batch = _ppo_batch(agent, seed=2)
    cfg = dict(
        minibatches=4,
        epochs=2,
        clip_param=0.2,
        desired_kl=0.01,
        value_loss_coef=1.0,
        entropy_coef=0.0,
        max_grad_norm=1.0,
    )
    opt = torch.optim.Adam(agent.parameters(), lr=1e-4)
    lr, _ = ps.ppo_update(agent, opt, batch, cfg, 1e-4, torch.Generator())
    # the first minibatch has KL = 0 exactly (policy = rollout policy): no change; after that the KL is tiny, so
    # every later minibatch multiplies the rate by 1.5 (7 of the 8 minibatches)
    assert lr == pytest.approx(1e-4 * 1.5**7)
    assert all(g["lr"] == lr for g in opt.param_groups)


# --- environment ---
@pytest.mark.parametrize(
    "task,actuated",
    [("acrobot", "elbow"), ("pendubot", "shoulder"), ("cartpole", "slider"), ("double_cartpole", "slider")],
)
def test_mjcf_loads_with_right_actuated_joint(task, actuated):
    m = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, ps.TASKS[task].xml))
    assert m.nu == 1
    joint = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, m.actuator_trnid[0, 0])
    assert joint == actuated
    assert m.actuator_ctrllimited[0] and tuple(m.actuator_ctrlrange[0]) == (-1.0, 1.0)
    assert round(1 / (60 * m.opt.timestep)) == 2  # 60 Hz control, two substeps


@pytest.mark.parametrize("task", PLANAR)
def test_observation_modes(task):
    full = ps.StabilizeVecEnv(ps.TASKS[task], 3, "full", sim_threads=1)
    novel = ps.StabilizeVecEnv(ps.TASKS[task], 3, "no-velocity", sim_threads=1)
    o_full, _ = full.reset(seed=0)
    o_nov, _ = novel.reset(seed=0)
    nv = full.model.nv
    assert o_full.shape[1] == o_nov.shape[1] + nv  # exactly the velocities are removed
    np.testing.assert_allclose(o_full[:, :-nv], o_nov)
    np.testing.assert_allclose(o_full[:, -nv:], full.state[:, 1 + full.model.nq :], rtol=1e-6)
    # wrap-safe: angle and angle + 2 pi give the same observation
    s = full.physics_state()
    shifted = s.qpos.copy()
    shifted[:, -1] += 2 * np.pi
    o2 = full.task.observe(PhysState(shifted, s.qvel, s.sensor, s.goal), True)
    np.testing.assert_allclose(o2, full.task.observe(s, True), atol=1e-9)


def test_initial_states_hang_down_and_bank_is_fixed():
    task = ps.TASKS["acrobot"]
    np.random.seed(1)
    torch.manual_seed(1)
    q1, v1, _ = ps.start_bank(task, 128)
    np.random.seed(2)  # the bank depends on no global seed (training seeds)
    torch.manual_seed(2)
    q2, _, _ = ps.start_bank(task, 128)
    np.testing.assert_array_equal(q1, q2)
    assert q1.shape == (128, 2) and np.all(np.abs(q1[:, 0] - np.pi) <= 0.2) and np.all(np.abs(v1) <= 0.2)


def test_env_autoreset_time_out_and_final_obs():
    task = ps.TASKS["cartpole"]
    env = ps.StabilizeVecEnv(task, 2, sim_threads=1)
    env.reset(seed=0)
    env.episode_step[:] = [task.episode_steps - 1, 0]
    obs, _, term, trunc, info = env.step(np.zeros((2, 1)))
    assert trunc.tolist() == [True, False] and not term.any()
    assert info["_final_obs"].tolist() == [True, False]
    assert env.episode_step.tolist() == [0, 1]
    assert not np.allclose(info["final_obs"][0], obs[0])  # env 0 was reset, its returned obs is the new start
    assert env.single_observation_space.shape == (5,) and env.observation_space.shape == (2, 5)


def test_cart_is_held_by_rail_limit_not_terminated():
    task = ps.TASKS["cartpole"]
    env = ps.StabilizeVecEnv(task, 1, sim_threads=1)
    env.reset_to(np.array([[2.3, np.pi]]), np.array([[3.0, 0.0]]), np.zeros((1, 0)))
    for _ in range(120):
        _, _, term, trunc, _ = env.step(np.ones((1, 1)))
        assert not term.any() and not trunc.any()
    assert env.state[0, 1] < 2.45  # the joint limit (2.4 m, soft) stops the cart


@pytest.mark.parametrize("bad", [np.nan, 1e12])
def test_divergence_resets_env_and_is_counted(bad):
    env = ps.StabilizeVecEnv(ps.TASKS["acrobot"], 3, sim_threads=1)
    env.reset(seed=0)
    env.state[1, 3] = bad  # a non-finite or huge velocity makes MuJoCo warn and stop that rollout
    pre_step_obs = env.observe()[1].copy()
    obs, reward, term, trunc, info = env.step(np.zeros((3, 1)))
    assert info["diverged"].tolist() == [False, True, False]
    assert trunc[1] and not trunc[0] and not trunc[2] and env.diverged_total == 1
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert (
        env.episode_step[1] == 0 and abs(env.state[1, 1] - np.pi) <= 0.2 and abs(env.state[1, 2]) <= 0.2
    )  # fresh start
    if np.isfinite(bad):  # the diverged env ends on its last valid state (speed-clamped), not on a made-up one
        pre_step_obs[-2:] = np.clip(pre_step_obs[-2:], -20.0, 20.0)
        np.testing.assert_allclose(info["final_obs"][1], pre_step_obs, rtol=1e-6)


def test_evaluation_counts_a_diverged_trajectory_as_outside():
    task = ps.TASKS["acrobot"]
    env = ps.StabilizeVecEnv(task, 2, sim_threads=1)
    agent = ps.Agent(env.single_observation_space.shape[0], 1, (4,), "tanh", 0.7)
    with torch.no_grad():
        for p in agent.actor.parameters():
            p.zero_()
    upright = (np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 0)))
    m = ps.evaluate(agent, env, upright, "cpu", None)  # zero torque from exact upright: stays inside
    assert m["success_rate"] == 1.0 and m["dwell"] == pytest.approx(10.0) and m["diverged"] == 0
    bad = (np.zeros((2, 2)), np.array([[0.0, 0.0], [np.nan, 0.0]]), np.zeros((2, 0)))
    m = ps.evaluate(agent, env, bad, "cpu", None)
    assert m["diverged"] == 1 and m["success_rate"] == 0.5 and m["dwell"] == pytest.approx(5.0)


def test_env_matches_plain_mujoco_stepping():
    task = ps.TASKS["double_cartpole"]
    env = ps.StabilizeVecEnv(task, 4, sim_threads=2)
    env.reset(seed=3)
    actions = np.random.default_rng(0).uniform(-2, 2, size=(5, 4, 1))
    m, d = env.model, mujoco.MjData(env.model)
    start = env.state.copy()
    for a in actions:
        env.step(a)
    for i in range(4):  # the same env stepped with mj_step in a Python loop
        mujoco.mj_setState(m, d, start[i], env.spec)
        for a in actions:
            d.ctrl[:] = a[i]
            for _ in range(env.substeps):
                mujoco.mj_step(m, d)
        np.testing.assert_allclose(env.state[i, 1:], np.concatenate([d.qpos, d.qvel]), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("task", ["cartpole", "quadcopter", "humanoid"])
def test_physics_threads_give_the_numbers_of_one_call_over_all_envs(task):
    # PhysicsThreads splits the envs into chunks run by the calling thread and helpers: every split gives the same
    # bits as one mujoco.rollout over all envs (each env's physics is independent); contacts (humanoid) included
    envs = [ps.StabilizeVecEnv(ps.TASKS[task], 13, sim_threads=threads) for threads in (1, 2, 3, 5)]
    assert [env._physics.threads for env in envs] == [1, 2, 3, 5]
    rng = np.random.default_rng(0)
    for env in envs:
        env.reset(seed=1)
    for _ in range(20):
        actions = rng.uniform(-1, 1, (13, envs[0].model.nu))
        outputs = [env.step(actions) for env in envs]
        for env, (obs, reward, *_rest) in zip(envs[1:], outputs[1:]):
            assert np.array_equal(env.state, envs[0].state) and np.array_equal(env.sensor, envs[0].sensor)
            assert np.array_equal(obs, outputs[0][0]) and np.array_equal(reward, outputs[0][1])
    pool = mujoco.rollout.Rollout(nthread=0)  # the same step as one plain call
    state, ctrl = envs[0].state.copy(), np.repeat(rng.uniform(-1, 1, (13, 1, envs[0].model.nu)), envs[0].substeps, 1)
    out, sensors = (
        np.zeros((13, envs[0].substeps, envs[0].nstate)),
        np.zeros((13, envs[0].substeps, envs[0].model.nsensordata)),
    )
    pool.rollout(
        [envs[0].model] * 13,
        [mujoco.MjData(envs[0].model)],
        state,
        ctrl,
        control_spec=mujoco.mjtState.mjSTATE_CTRL,
        nstep=envs[0].substeps,
        state=out,
        sensordata=sensors,
    )
    for env in envs:
        got = np.zeros_like(out)
        env._physics.step(state, ctrl, env.substeps, got, np.zeros_like(sensors))
        assert np.array_equal(got, out)
        helpers = list(env._physics._helpers)
        env.close()
        env.close()  # closing twice is harmless
        assert not any(thread.is_alive() for thread in helpers)


def test_step_outcome_is_the_conjunction_of_the_conditions_and_reports_franka_parts():
    # C_{i,t} is the conjunction of the task's Table 4 conditions; only Franka reports its parts (Fig. 6)
    for name, task in [*ps.TASKS.items(), ("franka_partial", ps.FRANKA_TARGETS["partial"])]:
        rng = np.random.default_rng(4)
        qpos, qvel, goal = task.sample_initial(rng, 64)
        s = PhysState(
            qpos + rng.normal(scale=0.3, size=qpos.shape),
            rng.normal(scale=0.2, size=qvel.shape),
            np.zeros((64, 0)),
            goal,
            rng.uniform(-1, 1, (64, 7 if "franka" in name else 21)),
        )
        features = task.features(s)
        r0, e_v, success, parts = task.step_outcome(s, features)
        r0_ref, e_v_ref = task.reward(s, features)
        conditions = task.conditions(s, features)
        assert np.array_equal(r0, r0_ref) and np.array_equal(e_v, e_v_ref)
        assert np.array_equal(success, np.logical_and.reduce(list(conditions.values())))
        assert np.array_equal(task.success(s), success) and np.array_equal(task.reward_terms(s)[0], r0)
        if "franka" in name:
            assert list(parts) == ["P_pR", "P_v"] and all(np.array_equal(parts[k], conditions[k]) for k in parts)
        else:
            assert parts is None


@pytest.mark.parametrize("task_name", ["cartpole", "quadcopter", "franka", "humanoid"])
def test_step_computes_the_task_features_once(task_name):
    # observation, reward and success of a step share one features() call; a reset adds one for the reset envs'
    # observation, if it uses them
    calls = []
    task = ps.TASKS[task_name]
    counted = dataclasses.replace(task, features=lambda s: calls.append(len(s.qpos)) or task.features(s))
    env = ps.StabilizeVecEnv(counted, 4, sim_threads=1)
    env.reset(seed=0)
    env.episode_step[:] = [0, 0, 0, task.episode_steps - 1]  # env 3 times out at this step
    calls.clear()
    obs, *_ = env.step(np.zeros((4, env.single_action_space.shape[0])))
    env.close()
    assert calls == ([4, 1] if task.observation_uses_features else [4])
    np.testing.assert_array_equal(obs, env.observe())


# --- CLI ---
@pytest.mark.parametrize("task", PLANAR)
def test_cli_smoke_per_task(task, tmp_path):
    out = run_cli("--task", task, "--runs-dir", str(tmp_path), *TINY)
    assert out.returncode == 0, out.stderr
    (run,) = os.listdir(tmp_path)
    files = set(os.listdir(tmp_path / run))
    assert {"config.json", "summary.json", "metrics.csv", "eval.jsonl", "checkpoints"} <= files
    assert any(f.startswith("events.out.tfevents") for f in files)
    cfg, _ = check_finished_run(tmp_path / run, iterations=2, steps_per_iteration=8 * 16)
    assert run == ps.default_run_name(cfg) and cfg == ps.resolve_config(
        ps.Args(task=task, num_envs=8, num_steps=16, iterations=2, checkpoint_interval=1, eval_bank_size=4, hidden=(8,))
    )


@pytest.mark.parametrize(
    "flags,needle",
    [
        (["--beta", "-1"], "--beta must be a finite number >= 0"),
        (["--velocity-cap", "0"], "--velocity-cap must be > 0"),
        (["--resume", "/nonexistent/run"], "no such checkpoint file or run folder"),
        (["--num-envs", "0"], "--num-envs must be >= 1"),
        (["--task", "humanoid", "--gamma", "1"], "--gamma 1 is not allowed for humanoid"),
        (["--num-envs", "3", "--num-steps", "5"], "num_envs * num_steps = 15 is not divisible by --minibatches 4"),
        (["--task", "pendubot", "--cart-damping", "1"], "--cart-damping is only for the tasks with a cart"),
    ],
)
def test_bad_input_one_line_error_and_no_run_folder(flags, needle, tmp_path, capsys):
    # in process (main returns the exit status); test_cli_bad_input_exit_status runs the script itself
    assert ps.main([*TINY, "--runs-dir", str(tmp_path / "runs"), *flags]) == 2
    err = capsys.readouterr().err
    assert needle in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "runs").exists()


def test_cli_bad_input_exit_status(tmp_path):
    for flags, needle in (
        (["--beta", "-1"], "--beta must be a finite number >= 0"),
        (["--task", "walker"], "error: invalid choice 'walker' for argument '--task'"),
    ):
        out = run_cli(*TINY, "--runs-dir", str(tmp_path / "runs"), *flags)
        assert out.returncode == 2 and needle in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    "flags,allowed",
    [
        (["--task", "walker"], ps.TASKS),
        (["--obs", "position"], ps.OBS_MODES),
        (["--preset", "gpu"], ps.PRESETS),
        (["--activation", "gelu"], ps.ACTIVATIONS),
        (["--task", "franka", "--franka-target", "half"], ps.FRANKA_TARGETS),
    ],
)
def test_choice_flags_are_types_and_a_bad_choice_is_one_line(flags, allowed, tmp_path, capsys):
    # Literal types: --help lists the choices, the parser refuses others, parse_cli folds tyro's box into one line
    with pytest.raises(SystemExit) as exit_info:
        ps.main(flags + ["--runs-dir", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"error: invalid choice '{flags[-1]}' for argument '{flags[-2]}'"), err
    assert "Expected one of: " + ", ".join(sorted(allowed)) in err, err
    assert not (tmp_path / "runs").exists()


def test_malformed_number_is_one_line(capsys):
    with pytest.raises(SystemExit) as exit_info:
        ps.main(["--seed", "one"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and err.strip().splitlines() == [
        "error: Error parsing --seed: invalid literal for int() with base 10: 'one'"
    ]


def test_help_into_a_closed_pipe_exits_quietly(tmp_path):
    # `--help | head`: the reader is gone before the help is written; no traceback, the status of a SIGPIPE
    read_end, write_end = os.pipe()
    os.close(read_end)
    with open(tmp_path / "stderr", "w") as err:
        proc = subprocess.run(
            [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), "--help"], stdout=write_end, stderr=err
        )
    os.close(write_end)
    assert proc.returncode == 128 + signal.SIGPIPE and (tmp_path / "stderr").read_text() == ""


def test_resume_incompatible_checkpoint_and_run_name_clash(tmp_path):
    runs = str(tmp_path / "runs")
    assert run_cli("--task", "cartpole", "--runs-dir", runs, "--run-name", "a", *TINY).returncode == 0
    ckpt = os.path.join(runs, "a", "checkpoints", "model_1.pt")
    out = run_cli("--task", "acrobot", "--resume", ckpt, "--runs-dir", runs, *TINY)
    assert out.returncode == 2 and "other settings (task: 'cartpole' -> 'acrobot')" in out.stderr
    out = run_cli("--task", "cartpole", "--obs", "no-velocity", "--resume", ckpt, "--runs-dir", runs, *TINY)
    assert out.returncode == 2 and "other settings (obs: 'full' -> 'no-velocity')" in out.stderr
    bad = tmp_path / "junk.pt"
    bad.write_text("not a checkpoint")
    out = run_cli("--resume", str(bad), "--runs-dir", runs, *TINY)
    assert out.returncode == 2 and "not a ppo_stabilize checkpoint" in out.stderr
    out = run_cli("--task", "cartpole", "--beta", "1", "--runs-dir", runs, "--run-name", "a", *TINY)
    assert out.returncode == 2 and "already exists with another config (beta: 0.0 -> 1.0)" in out.stderr
    assert sorted(os.listdir(runs)) == ["a"]
    # the same config again: the finished run is reported, not overwritten
    before = (tmp_path / "runs" / "a" / "summary.json").read_text()
    out = run_cli("--task", "cartpole", "--runs-dir", runs, "--run-name", "a", *TINY)
    assert out.returncode == 0 and "already finished" in out.stdout
    assert (tmp_path / "runs" / "a" / "summary.json").read_text() == before


def test_a_run_folder_in_use_is_refused_and_left_alone(tmp_path):
    runs = tmp_path / "runs"
    assert run_cli("--task", "cartpole", "--runs-dir", str(runs), "--run-name", "a", *TINY).returncode == 0
    (runs / "a" / "summary.json").unlink()  # as if interrupted after its last checkpoint
    before = {name: (runs / "a" / name).read_bytes() for name in ("metrics.csv", "eval.jsonl")}
    with open(runs / "a" / ".lock", "a+") as held:  # another trainer on this folder
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.seek(0)
        held.truncate()
        held.write("4242\n")
        held.flush()
        out = run_cli("--task", "cartpole", "--runs-dir", str(runs), "--run-name", "a", *TINY)
    assert out.returncode == 2 and "is in use by another training process (pid 4242)" in out.stderr
    assert {name: (runs / "a" / name).read_bytes() for name in before} == before  # its logs untouched
    # once the other process is gone (the lock is released with it), the same command resumes the run
    out = run_cli("--task", "cartpole", "--runs-dir", str(runs), "--run-name", "a", *TINY)
    assert out.returncode == 0 and "resuming" in out.stdout and (runs / "a" / "summary.json").exists()


def test_seed_reproducibility_and_resume_continues_exactly(tmp_path):
    runs = str(tmp_path / "runs")
    flags = ["--task", "pendubot", "--runs-dir", runs, *TINY]
    flags[flags.index("--iterations") + 1] = "4"
    assert run_cli(*flags, "--run-name", "x").returncode == 0
    assert run_cli(*flags, "--run-name", "y").returncode == 0

    def metrics(name):  # drop wall-clock columns
        rows = (tmp_path / "runs" / name / "metrics.csv").read_text().splitlines()
        return [",".join(c for j, c in enumerate(r.split(",")) if j not in (2, 3)) for r in rows]

    assert metrics("x") == metrics("y")
    # a run stopped after iteration 1 and resumed to 4 iterations reproduces the uninterrupted run
    short = list(flags)
    short[short.index("--iterations") + 1] = "2"
    assert run_cli(*short, "--run-name", "z").returncode == 0
    out = run_cli(*flags, "--resume", os.path.join(runs, "z"))
    assert out.returncode == 0, out.stderr
    assert metrics("z") == metrics("x")
    ex = [json.loads(line)["dwell"] for line in (tmp_path / "runs" / "x" / "eval.jsonl").read_text().splitlines()]
    ez = [json.loads(line)["dwell"] for line in (tmp_path / "runs" / "z" / "eval.jsonl").read_text().splitlines()]
    assert ex == ez


def test_paper_preset_is_tables_5_and_6():
    cfg = ps.resolve_config(ps.Args(task="acrobot", preset="paper"))
    assert (cfg["num_envs"], cfg["num_steps"], cfg["iterations"], cfg["checkpoint_interval"]) == (4096, 600, 2300, 150)
    assert cfg["hidden"] == [256, 256, 256] and cfg["activation"] == "lrelu"
    assert (cfg["learning_rate"], cfg["desired_kl"], cfg["init_std"], cfg["entropy_coef"]) == (1e-3, 0.01, 0.7, 0.005)
    assert (cfg["epochs"], cfg["minibatches"], cfg["gamma"], cfg["gae_lambda"], cfg["clip_param"]) == (
        5,
        4,
        0.99,
        0.95,
        0.2,
    )
    assert cfg["action_clip"] is None and cfg["value_loss_coef"] == 1.0 and cfg["max_grad_norm"] == 1.0
    assert cfg["eval_bank_size"] == 128
    # every field can still be overridden
    assert ps.resolve_config(ps.Args(task="acrobot", preset="paper", num_envs=16))["num_envs"] == 16


def test_paper_preset_first_iteration_runs(tmp_path):
    out = run_cli(
        "--task",
        "double_cartpole",
        "--preset",
        "paper",
        "--num-envs",
        "32",
        "--iterations",
        "1",
        "--eval-bank-size",
        "4",
        "--runs-dir",
        str(tmp_path),
        "--no-progress",
    )
    assert out.returncode == 0, out.stderr
    (run,) = os.listdir(tmp_path)
    cfg = json.loads((tmp_path / run / "config.json").read_text())
    assert cfg["hidden"] == [256, 256, 256] and cfg["num_steps"] == 600
    assert sorted(os.listdir(tmp_path / run / "checkpoints")) == ["best.pt", "model_0.pt"]


def test_joint_speed_limit_clamps_runaway_spinning():
    task = ps.TASKS["pendubot"]
    env = ps.StabilizeVecEnv(task, 1, sim_threads=1)
    env.reset_to(np.array([[np.pi, 0.0]]), np.array([[19.9, 0.0]]), np.zeros((1, 0)))
    for _ in range(600):  # bang-bang pumping along the motion: without the clamp speeds reach hundreds of rad/s
        env.step(np.sign(env.state[:, 3:4]) + (env.state[:, 3:4] == 0))
        assert np.all(np.abs(env.state[:, 3:]) <= 20.0)
    assert env.diverged_total == 0


# --- --speed-limit and --cart-damping (physics sensitivity flags of the planar tasks) ---
def stepped_by_hand(env, qpos, qvel, action):
    """One control step of env's model with plain mj_step (no clamp): the reference for the clamp tests."""
    m, d = env.model, mujoco.MjData(env.model)
    d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, action
    for _ in range(env.substeps):
        mujoco.mj_step(m, d)
    return d.qvel.copy()


@pytest.mark.parametrize(
    "task,limit,qvel,clamped",
    [
        ("cartpole", 5.0, [12.0, 15.0], [10.0, 5.0]),  # the cart keeps its 10 m/s, the hinge gets the new 5 rad/s
        ("pendubot", 5.0, [15.0, -15.0], [5.0, -5.0]),
        ("double_cartpole", 30.0, [0.0, 25.0, -25.0], None),  # above the default 20, below the new 30: not clamped
        ("acrobot", math.inf, [25.0, 0.0], None),  # inf: no clamp
    ],
)
def test_speed_limit_sets_the_hinge_clamp_applied_in_step(task, limit, qvel, clamped):
    cfg = ps.resolve_config(ps.Args(task=task, speed_limit=limit))
    env = ps.StabilizeVecEnv(ps.task_of(cfg), 1, sim_threads=1)
    qpos = np.zeros(env.model.nq)
    qpos[env.task.hinge_dofs[0]] = np.pi  # hanging down
    env.reset_to(qpos[None], np.array([qvel]), np.zeros((1, 0)))
    env.step(np.zeros((1, 1)))
    after = env.state[0, 1 + env.model.nq :]
    free = stepped_by_hand(env, qpos, qvel, 0.0)
    if clamped is None:
        np.testing.assert_allclose(after, free, rtol=1e-12)
        assert np.abs(free).max() > 20.0  # the default clamp would have acted
    else:
        assert np.abs(free - np.array(clamped)).min() > 0.5  # free motion is well past the clamp
        np.testing.assert_array_equal(after, clamped)


def test_default_speed_limit_stays_20_rad_s():
    env = ps.StabilizeVecEnv(ps.task_of(ps.resolve_config(ps.Args(task="cartpole"))), 1, sim_threads=1)
    env.reset_to(np.array([[0.0, np.pi]]), np.array([[0.0, 25.0]]), np.zeros((1, 0)))
    env.step(np.zeros((1, 1)))
    assert env.state[0, 4] == 20.0


def hand_cartpole_step(x, theta, v, omega, damping, substeps=2, h=1 / 120):
    """assets/cartpole.xml by hand (cart 1 kg; pole 0.5 kg, centre of mass 0.5 m up the pole, I_com 1/24 kg m^2;
    theta about +y, 0 up): M(q) qdd + bias = F, stepped by MuJoCo's Euler with implicit joint damping,
    (M + h diag(b, 0)) qdd = -b v - bias, then v += h qdd, q += h v. Zero force."""
    mc, mp, lc, inertia, g = 1.0, 0.5, 0.5, 0.041666666666667, 9.81
    for _ in range(substeps):
        mass = np.array([[mc + mp, mp * lc * math.cos(theta)], [mp * lc * math.cos(theta), inertia + mp * lc**2]])
        bias = np.array([-mp * lc * math.sin(theta) * omega**2, -mp * g * lc * math.sin(theta)])
        qdd = np.linalg.solve(mass + h * np.diag([damping, 0.0]), np.array([-damping * v, 0.0]) - bias)
        v, omega = v + h * qdd[0], omega + h * qdd[1]
        x, theta = x + h * v, theta + h * omega
    return np.array([x, theta, v, omega])


def test_cart_damping_decelerates_the_cart_as_mujocos_implicit_damping():
    start = (0.0, np.pi - 0.3, 2.0, 1.0)  # coasting at 2 m/s, the pole swinging: coupling and gravity both active
    after = {}
    for damping in (0.0, 10.0):
        cfg = ps.resolve_config(ps.Args(task="cartpole", cart_damping=damping))
        env = ps.StabilizeVecEnv(ps.task_of(cfg), 1, sim_threads=1)
        env.reset_to(np.array([start[:2]]), np.array([start[2:]]), np.zeros((1, 0)))
        env.step(np.zeros((1, 1)))
        after[damping] = env.state[0, 1:].copy()
        np.testing.assert_allclose(after[damping], hand_cartpole_step(*start, damping), rtol=1e-12, atol=1e-13)
    assert after[0.0][2] - after[10.0][2] > 0.2  # 10 N s/m: ~0.26 m/s less after one control step
    # the same as the damping written in the MJCF
    with open(os.path.join(ASSETS, "cartpole.xml")) as f:
        xml = f.read()
    assert xml.count('damping="0"') == 2
    m = mujoco.MjModel.from_xml_string(xml.replace('range="-2.4 2.4" damping="0"', 'range="-2.4 2.4" damping="10"'))
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = start[:2], start[2:]
    for _ in range(2):
        mujoco.mj_step(m, d)
    np.testing.assert_allclose(np.concatenate([d.qpos, d.qvel]), after[10.0], rtol=1e-12, atol=1e-13)
    # double cartpole: the slider only; default: no damping anywhere
    env = ps.StabilizeVecEnv(
        ps.task_of(ps.resolve_config(ps.Args(task="double_cartpole", cart_damping=2.5))), 1, sim_threads=1
    )
    assert env.model.dof_damping.tolist() == [2.5, 0.0, 0.0]
    env = ps.StabilizeVecEnv(ps.task_of(ps.resolve_config(ps.Args(task="cartpole"))), 1, sim_threads=1)
    assert env.model.dof_damping.tolist() == [0.0, 0.0]


def test_physics_flags_enter_config_and_name_only_when_set():
    default = ps.resolve_config(ps.Args(task="cartpole", seed=0))
    assert "speed_limit" not in default and "cart_damping" not in default
    assert ps.default_run_name(default) == "cartpole__beta0__capnone__full__cpu__s0__f7f8c551"  # results/ records
    assert ps.task_of(default) is ps.TASKS["cartpole"]
    cfg = ps.resolve_config(ps.Args(task="cartpole", speed_limit=5.0))
    assert cfg == dict(default, speed_limit=5.0)
    assert ps.default_run_name(cfg).startswith("cartpole_vmax5__beta0__capnone__full__cpu__s0__")
    assert ps.task_of(cfg).speed_limit.tolist() == [10.0, 5.0] and ps.TASKS["cartpole"].speed_limit.tolist() == [
        10.0,
        20.0,
    ]  # the table's row is not modified
    cfg = ps.resolve_config(ps.Args(task="cartpole", cart_damping=10.0))
    assert cfg == dict(default, cart_damping=10.0) and ps.task_of(cfg).cart_damping == 10.0
    assert ps.default_run_name(cfg).startswith("cartpole_damp10__beta0__")
    both = ps.resolve_config(ps.Args(task="double_cartpole", speed_limit=200.0, cart_damping=2.5, seed=3))
    assert ps.default_run_name(both).startswith("double_cartpole_vmax200_damp2.5__beta0__capnone__full__cpu__s3__")
    assert ps.task_of(both).speed_limit.tolist() == [10.0, 200.0, 200.0]
    # the physics sensitivity runs of the pendubot (runs/ of this project) keep their names
    assert (
        ps.default_run_name(ps.resolve_config(ps.Args(task="pendubot", seed=42, speed_limit=200.0)))
        == "pendubot_vmax200__beta0__capnone__full__cpu__s42__9477c161"
    )


def test_committed_records_resolve_to_their_own_config_and_name():
    # every record under results/ is keyed by its run name: its config, given back to resolve_config as flags, must
    # come out unchanged and hash to the same name (a new flag or default must leave them all alone)
    fields = {f.name for f in dataclasses.fields(ps.Args)}
    checked = 0
    for path in sorted(glob.glob(os.path.join(ROOT, "results", "**", "config.json"), recursive=True)):
        with open(path) as f:
            cfg = json.load(f)
        if not {"task", "beta", "preset"} <= set(cfg):  # not a ppo_stabilize config
            continue
        if os.sep + "hold_window" + os.sep in path:  # a long run's config without its stopping rule, in its folder
            continue
        args = ps.Args(**{k: tuple(v) if k == "hidden" else v for k, v in cfg.items() if k in fields})
        assert ps.resolve_config(args) == cfg, path
        name = os.path.basename(os.path.dirname(path))
        ended = {  # the summaries of earlier stretches (a run continued with a larger --iterations)
            int(n[17:-5]): n
            for n in os.listdir(os.path.dirname(path))
            if re.fullmatch(r"summary_ended_at_\d+\.json", n)
        }
        if ended:  # its name is that of its first budget
            with open(os.path.join(os.path.dirname(path), ended[min(ended)])) as f:
                cfg = dict(cfg, iterations=json.load(f)["iterations"])
        if len(name.split("__")) == 7:  # a default run name (not a --run-name)
            assert ps.default_run_name(cfg) == name, path
        checked += 1
    assert checked >= 100


@pytest.mark.parametrize(
    "flags,needle",
    [
        (
            ["--task", "acrobot", "--cart-damping", "1"],
            "--cart-damping is only for the tasks with a cart (cartpole, double_cartpole), not acrobot",
        ),
        (
            ["--task", "quadcopter", "--speed-limit", "5"],
            "--speed-limit is only for the planar tasks (acrobot, pendubot, cartpole, double_cartpole), not quadcopter",
        ),
        (["--speed-limit", "0"], "--speed-limit must be > 0 rad/s (or None for the task's), got 0.0"),
        (["--speed-limit", "-3"], "--speed-limit must be > 0 rad/s (or None for the task's), got -3.0"),
        (["--speed-limit", "nan"], "--speed-limit must be > 0 rad/s (or None for the task's), got nan"),
        (["--cart-damping", "-1"], "--cart-damping must be a finite number >= 0 N s/m, got -1.0"),
        (["--cart-damping", "inf"], "--cart-damping must be a finite number >= 0 N s/m, got inf"),
        (["--cart-damping", "nan"], "--cart-damping must be a finite number >= 0 N s/m, got nan"),
        # a batch that the minibatches do not divide (rsl_rl's batch // minibatches would drop the rest)
        (
            ["--num-envs", "3", "--num-steps", "5", "--minibatches", "4"],
            "num_envs * num_steps = 15 is not divisible by --minibatches 4",
        ),
        (
            ["--num-envs", "3", "--num-steps", "5", "--minibatches", "7"],
            "num_envs * num_steps = 15 is not divisible by --minibatches 7",
        ),
        (
            ["--num-envs", "3", "--num-steps", "5", "--minibatches", "16"],
            "num_envs * num_steps = 15 is smaller than --minibatches 16",
        ),
    ],
)
def test_new_bad_input_one_line_exit_2_nothing_written(flags, needle, tmp_path, capsys):
    assert ps.main([*TINY, "--runs-dir", str(tmp_path / "runs"), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert not os.listdir(tmp_path)


def test_unusable_runs_dir_is_refused_before_anything_is_written(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    for runs_dir, needle in (
        (blocker, f"--runs-dir {blocker}: it exists and is not a directory"),
        (blocker / "runs", f"--runs-dir {blocker / 'runs'}: {blocker} is not a directory"),
    ):
        assert ps.main([*TINY, "--runs-dir", str(runs_dir)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
    # a run folder name taken by a file
    runs = tmp_path / "runs"
    runs.mkdir()
    (runs / "taken").write_text("")
    assert ps.main([*TINY, "--runs-dir", str(runs), "--run-name", "taken"]) == 2
    assert f"run folder {runs / 'taken'}: it exists and is not a directory" in capsys.readouterr().err
    # a directory this user may not write (root may write anywhere: os.access stands in for the permission bits)
    real_access = os.access
    monkeypatch.setattr(ps.os, "access", lambda p, mode: False if str(p) == str(runs) else real_access(p, mode))
    assert ps.main([*TINY, "--runs-dir", str(runs)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--runs-dir {runs}: it is not writable" in err, err
    assert ps.main([*TINY, "--runs-dir", str(runs / "deeper" / "still")]) == 2
    assert f"{runs} is not writable, so the folder cannot be created" in capsys.readouterr().err
    assert sorted(os.listdir(tmp_path)) == ["a_file", "runs"] and os.listdir(runs) == ["taken"]
    assert blocker.read_text() == "not a folder"


# --- resume: after a hard kill, from an older checkpoint, with a changed config ---
SIX = [*TINY, "--task", "cartpole", "--iterations", "6", "--checkpoint-interval", "2"]  # checkpoints 0, 2, 4, 5


@pytest.fixture(scope="module")
def six_iteration_run(tmp_path_factory):
    """An uninterrupted 6-iteration cartpole run (the reference), made once for the resume tests."""
    runs = tmp_path_factory.mktemp("six")
    assert ps.main([*SIX, "--runs-dir", str(runs), "--run-name", "ref"]) == 0
    return runs / "ref"


def timing_free(run_dir):
    """metrics.csv without its wall-clock columns, eval.jsonl and summary.json without wall_s."""
    rows = (run_dir / "metrics.csv").read_text().splitlines()
    drop = [ps.METRIC_FIELDS.index("wall_s"), ps.METRIC_FIELDS.index("sps")]
    metrics = [[c for j, c in enumerate(r.split(",")) if j not in drop] for r in rows]
    evals = [
        {k: v for k, v in json.loads(line).items() if k != "wall_s"}
        for line in (run_dir / "eval.jsonl").read_text().splitlines()
    ]
    summary = json.loads((run_dir / "summary.json").read_text())
    summary = {k: v for k, v in summary.items() if k not in ("wall_s", "run_dir", "provenance")}  # its command line
    for key in ("final", "best", "paper_cadence_best"):
        summary[key] = {k: v for k, v in summary[key].items() if k != "wall_s"}
    return metrics, evals, summary


def test_resume_after_a_hard_kill_continues_exactly(six_iteration_run, tmp_path):
    runs = tmp_path / "runs"
    killed = runs / "ref"
    proc = subprocess.Popen(
        [sys.executable, os.path.join(ROOT, "ppo_stabilize.py"), *SIX, "--runs-dir", str(runs), "--run-name", "ref"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 240
    while not (killed / "checkpoints" / "model_2.pt").exists():  # the checkpoint of iteration 2 is on disk
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)  # no handler runs: what the process had written stays as it was
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL and not (killed / "summary.json").exists()
    last = max(int(f[6:-3]) for f in os.listdir(killed / "checkpoints") if f.startswith("model_"))
    assert last in (2, 4)
    # whatever the kill left after that checkpoint, plus rows of iterations never checkpointed and a torn line
    with open(killed / "metrics.csv", "a") as f:
        f.write(",".join([str(last + 1)] + ["123"] * (len(ps.METRIC_FIELDS) - 1)) + "\n" + f"{last + 1},9")
    with open(killed / "eval.jsonl", "a") as f:
        f.write(json.dumps(dict(iteration=last + 1, dwell=99.0, success_rate=1.0)) + '\n{"iteration": ')
    # the same command again continues from the last checkpoint
    assert ps.main([*SIX, "--runs-dir", str(runs), "--run-name", "ref"]) == 0
    assert timing_free(killed) == timing_free(six_iteration_run)
    assert sorted(os.listdir(killed / "checkpoints")) == sorted(os.listdir(six_iteration_run / "checkpoints"))
    for name in ("model_5.pt", "best.pt"):  # the same weights, optimizer and normalizer
        a, b = (torch.load(d / "checkpoints" / name, weights_only=False) for d in (killed, six_iteration_run))
        assert a["iteration"] == b["iteration"] and a["learning_rate"] == b["learning_rate"]
        for key in b["agent"]:
            assert torch.equal(a["agent"][key], b["agent"][key]), key


def file_digests(folder):
    return {
        os.path.relpath(p, folder): hashlib.sha256(open(p, "rb").read()).hexdigest()
        for p in glob.glob(os.path.join(folder, "**"), recursive=True)
        if os.path.isfile(p)
    }


def test_resume_from_an_older_checkpoint_sets_the_later_ones_aside(six_iteration_run, tmp_path, capsys):
    run = tmp_path / "ref"
    shutil.copytree(six_iteration_run, run)
    before = file_digests(run)
    assert ps.main([*SIX, "--runs-dir", str(tmp_path), "--resume", str(run / "checkpoints" / "model_2.pt")]) == 0
    assert "checkpoints after iteration 2 moved to" in capsys.readouterr().out
    (aside,) = glob.glob(str(run / "checkpoints" / "abandoned_after_2_*"))
    assert sorted(os.listdir(aside)) == ["best.pt", "model_4.pt", "model_5.pt"]
    for name in os.listdir(aside):  # moved, byte for byte; nothing deleted
        assert file_digests(aside)[name] == before[os.path.join("checkpoints", name)]
    # the branch continued from iteration 2 is the same deterministic run again, its best.pt its own best
    assert timing_free(run) == timing_free(six_iteration_run)
    assert sorted(f for f in os.listdir(run / "checkpoints") if f.endswith(".pt")) == sorted(
        os.listdir(six_iteration_run / "checkpoints")
    )
    best = json.loads((run / "summary.json").read_text())["best"]
    assert torch.load(run / "checkpoints" / "best.pt", weights_only=False)["iteration"] == best["iteration"]


def test_resume_of_a_finished_run_is_refused_whatever_the_path_form(six_iteration_run, tmp_path, capsys, monkeypatch):
    # a budget at or below what the run has done trains nothing: refused in one line, the folder byte for byte as it
    # was, however the run or its checkpoint is named (relative, trailing slash, '..', a symlink, the checkpoint)
    run = tmp_path / "runs_t" / "ref"
    shutil.copytree(six_iteration_run, run)
    os.symlink(run, tmp_path / "link")
    before = file_digests(run)
    monkeypatch.chdir(tmp_path)
    forms = ["runs_t/ref", "runs_t/ref/", str(run), "./runs_t/../runs_t/ref", "link", "link/"]
    forms += ["runs_t/ref/checkpoints/model_5.pt", "link/checkpoints/model_5.pt", str(run / "checkpoints/model_5.pt")]
    for form in forms:
        for iterations in ("1", "6"):
            assert ps.main([*SIX, "--resume", form, "--iterations", iterations]) == 2, (form, iterations)
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and "the run has done 6 iterations; give --iterations above 6" in err
            assert file_digests(run) == before, (form, iterations)
    # an older checkpoint with a budget that trains nothing from it would only set the later ones aside
    for form in ("runs_t/ref/checkpoints/model_2.pt", "link/checkpoints/model_2.pt"):
        for iterations in ("2", "3"):
            assert ps.main([*SIX, "--resume", form, "--iterations", iterations]) == 2, (form, iterations)
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and "the checkpoint has done 3 iterations" in err, err
    assert file_digests(run) == before and sorted(os.listdir(tmp_path)) == ["link", "runs_t"]


def test_resume_with_another_config_is_refused_and_nothing_written(six_iteration_run, tmp_path, capsys, monkeypatch):
    run = tmp_path / "ref"
    shutil.copytree(six_iteration_run, run)
    (run / "summary.json").unlink()  # interrupted: the plain command would resume it
    before = file_digests(run)
    for flags, differs in (
        (["--beta", "1"], "beta: 0.0 -> 1.0"),
        (["--num-envs", "4"], "num_envs: 8 -> 4"),
        (["--speed-limit", "5"], "speed_limit: None -> 5.0"),
        (["--seed", "1", "--gamma", "0.9"], "seed: 0 -> 1; gamma: 0.99 -> 0.9"),
    ):
        assert ps.main([*SIX, "--runs-dir", str(tmp_path), "--resume", str(run), *flags]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert f"the run was made with other settings ({differs}); give only --iterations" in err, err
    # a run folder this user may not write (os.access stands in for the permission bits: tests run as root)
    with monkeypatch.context() as patch:
        real_access = os.access
        patch.setattr(ps.os, "access", lambda p, mode: False if str(p) == str(run) else real_access(p, mode))
        assert ps.main([*SIX, "--runs-dir", str(tmp_path), "--resume", str(run)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"--resume {run}: run folder {run}: it is not writable" in err, err
    assert file_digests(run) == before and sorted(os.listdir(tmp_path)) == ["ref"]
    # --iterations may change: 8 iterations continue the 6 (checkpoint 5 is the latest)
    assert ps.main([*SIX, "--runs-dir", str(tmp_path), "--resume", str(run), "--iterations", "8"]) == 0
    metrics, _, _ = timing_free(run)
    assert [int(r[0]) for r in metrics[1:]] == list(range(8))
    assert metrics[:7] == timing_free(six_iteration_run)[0]


def test_resume_refuses_a_checkpoint_whose_config_has_a_flag_left_out(six_iteration_run, tmp_path):
    # a --speed-limit run resumed without the flag would go on with the task's default physics
    ckpt = torch.load(six_iteration_run / "checkpoints" / "model_2.pt", weights_only=False)
    ckpt["config"] = dict(ckpt["config"], speed_limit=15.0)
    torch.save(ckpt, tmp_path / "model_2.pt")
    cfg = ps.resolve_config(
        ps.Args(
            task="cartpole",
            num_envs=8,
            num_steps=16,
            iterations=6,
            checkpoint_interval=2,
            eval_bank_size=4,
            hidden=(8,),
        )
    )
    assert ckpt["config"] == dict(cfg, speed_limit=15.0)
    with pytest.raises(ConfigError, match=r"config differs from the checkpoint's in speed_limit \(only"):
        ps.load_checkpoint(str(tmp_path / "model_2.pt"), cfg)
    assert ps.load_checkpoint(str(tmp_path / "model_2.pt"), dict(cfg, speed_limit=15.0))["iteration"] == 2


def test_truncate_log_keeps_rows_up_to_the_checkpoint_and_drops_a_torn_line(tmp_path):
    csv_path, jsonl_path = tmp_path / "metrics.csv", tmp_path / "eval.jsonl"
    csv_path.write_text("iteration,env_steps\n0,8\n1,16\n2,24\n3,3")  # torn: "3,3" has no newline
    jsonl_path.write_text('{"iteration": 0}\n{"iteration": 2}\n{"iteration": 4}\n{"iter')
    truncate_log(str(csv_path), 2)
    truncate_log(str(jsonl_path), 2)
    assert csv_path.read_text() == "iteration,env_steps\n0,8\n1,16\n2,24\n"
    assert jsonl_path.read_text() == '{"iteration": 0}\n{"iteration": 2}\n'


# --- the best evaluation ---
def test_best_evaluation_is_the_highest_dwell_then_success_earliest_on_ties():
    sequence = [
        (0, 0.0, 0.0),
        (10, 2.0, 0.5),
        (20, 2.0, 0.5),  # 20 ties 10 exactly: 10 stays
        (30, 1.5, 1.0),  # a higher success rate does not beat a longer dwell
        (40, 2.0, 0.75),  # same dwell, higher success: 40
        (50, 3.0, 0.25),
        (60, 3.0, 0.25),
        (70, 2.9, 1.0),
    ]
    best, chosen = None, []
    for iteration, dwell, success in sequence:
        e = dict(iteration=iteration, dwell=dwell, success_rate=success, occupancy=0.0)
        if is_better_evaluation(e, best):
            best = e
        chosen.append(best["iteration"])
    assert chosen == [0, 10, 10, 10, 40, 50, 50, 50]


# --- the randomized episode clock (Isaac Lab's init_at_random_ep_len) ---
def test_randomized_episode_clock_is_seeded_and_spreads_the_time_outs():
    task = ps.TASKS["cartpole"]
    T, N = task.episode_steps, 64

    def clocked(seed):
        env = ps.StabilizeVecEnv(task, N, seed=seed, sim_threads=1)
        env.reset()
        env.randomize_episode_clock()
        return env

    env = clocked(5)
    clock = env.episode_step.copy()
    assert clock.min() >= 0 and clock.max() < T and len(set(clock.tolist())) > 50  # ~61 distinct of 600
    np.testing.assert_array_equal(clocked(5).episode_step, clock)
    assert not np.array_equal(clocked(6).episode_step, clock)
    rng = np.random.default_rng(5)  # the env's generator: the starts are drawn first, then the clock
    task.sample_initial(rng, N)
    np.testing.assert_array_equal(clock, rng.integers(0, T, size=N))
    # env i times out after T - clock[i] steps, then runs whole episodes: within T steps exactly once each
    first, count = np.full(N, -1), np.zeros(N, dtype=int)
    for t in range(1, T + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros((N, 1)))
        assert not terminated.any()
        first[truncated & (first < 0)] = t
        count += truncated
    np.testing.assert_array_equal(first, T - clock)
    assert (count == 1).all()
    np.testing.assert_array_equal(env.episode_step, clock)


def test_next_step_autoreset_and_a_cleanrl_style_wrapper_stack():
    # gymnasium's stateful vector wrappers need NEXT_STEP (or DISABLED) autoreset; SAME_STEP stays the default
    from gymnasium.vector import AutoresetMode
    from gymnasium.wrappers import vector as vw

    task = ps.TASKS["cartpole"]
    env = ps.StabilizeVecEnv(task, 3, sim_threads=1, autoreset_mode=AutoresetMode.NEXT_STEP)
    assert ps.StabilizeVecEnv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    env.reset(seed=1)
    env.episode_step[:] = [task.episode_steps - 1, 0, 0]  # env 0 times out at the next step
    obs, reward, terminated, truncated, info = env.step(np.zeros((3, 1)))
    assert truncated.tolist() == [True, False, False] and "final_obs" not in info
    last = obs[0].copy()
    np.testing.assert_array_equal(last, env.observe()[0])  # the ended env keeps its last observation for now
    obs, reward, terminated, truncated, info = env.step(np.ones((3, 1)))  # its action is ignored: it restarts
    assert reward[0] == 0.0 and not truncated[0] and not terminated[0] and env.episode_step[0] == 0
    assert not np.array_equal(obs[0], last) and reward[1] != 0.0
    env.close()

    env = ps.StabilizeVecEnv(task, 4, sim_threads=1, autoreset_mode=AutoresetMode.NEXT_STEP)
    wrapped = vw.NormalizeReward(vw.NormalizeObservation(vw.ClipAction(vw.RecordEpisodeStatistics(env))))
    wrapped.reset(seed=0)
    rng, lengths = np.random.default_rng(0), []
    for _ in range(task.episode_steps + 2):
        obs, reward, terminated, truncated, info = wrapped.step(rng.uniform(-2, 2, (4, 1)).astype(np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        if "episode" in info:
            lengths += info["episode"]["l"][info["_episode"]].tolist()
    assert lengths == [task.episode_steps] * 4  # every env's time-out, recorded once
    wrapped.close()


def test_an_unclosed_env_leaves_no_physics_thread_behind():
    # the helper threads hold only the shared work, not the env: an env dropped without close() ends its helpers
    import gc
    import threading

    env = ps.StabilizeVecEnv(ps.TASKS["cartpole"], 8, sim_threads=3)
    env.reset(seed=0)
    env.step(np.zeros((8, 1)))
    helpers = list(env._physics._helpers)
    assert len(helpers) == 2 and all(t.is_alive() for t in helpers)
    del env
    gc.collect()
    for thread in helpers:
        thread.join(timeout=10)
    assert not any(t.is_alive() for t in helpers)
    assert not [t for t in threading.enumerate() if t in helpers]


def test_physics_threads_failure_paths():
    # a helper's error is raised by the step it happened in and not by the next one; a step after close() raises
    # (and does not wait for helpers that are gone); outputs that are not C-contiguous are refused
    env = ps.StabilizeVecEnv(ps.TASKS["cartpole"], 8, sim_threads=2)
    env.reset(seed=0)
    physics, work = env._physics, env._physics._work
    rollout = work.rollouts[1]

    class Failing:
        def rollout(self, *args, **kwargs):
            raise RuntimeError("helper failed")

    class Slow:  # the caller's chunks take 5 ms each: the helper is awake before they run out
        def rollout(self, *args, **kwargs):
            time.sleep(0.005)
            return caller.rollout(*args, **kwargs)

    caller, work.chunk = work.rollouts[0], 1
    work.rollouts[0], work.rollouts[1] = Slow(), Failing()
    with pytest.raises(RuntimeError, match="helper failed"):
        env.step(np.zeros((8, 1)))
    work.rollouts[0], work.rollouts[1] = caller, rollout
    env.step(np.zeros((8, 1)))  # the old error is not raised again
    out = np.zeros((8, env.substeps, env.nstate))[:, ::1]
    with pytest.raises(ValueError, match="C-contiguous"):
        physics.step(env.state, env._ctrl, env.substeps, np.asfortranarray(out), np.zeros((8, env.substeps, 0)))
    env.close()
    with pytest.raises(RuntimeError, match="after close"):
        physics.step(env.state, env._ctrl, env.substeps, out, np.zeros((8, env.substeps, 0)))


# --- interrupted runs, bad run names and seeds, budgets a resume cannot train ---
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_between_checkpoints_keeps_its_iteration_and_resumes_exactly(
    six_iteration_run, tmp_path, monkeypatch, capsys, sig
):
    runs, logged = tmp_path / "runs", RunLog.log_iteration

    def log_then_signal(log, row, physics_ms):
        logged(log, row, physics_ms)
        if row["iteration"] == 3:  # between the checkpoints of iterations 2 and 4
            os.kill(os.getpid(), sig)

    monkeypatch.setattr(RunLog, "log_iteration", log_then_signal)
    handlers = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]  # SIG_IGN in a background job
    assert ps.main([*SIX, "--runs-dir", str(runs), "--run-name", "ref"]) == 128 + sig
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith(f"{signal.Signals(sig).name}: stopped after iteration 3") and "resume" in out[-1]
    run = runs / "ref"
    assert (run / "checkpoints" / "model_3.pt").exists() and not (run / "summary.json").exists()
    assert [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)] == handlers  # the handlers are put back
    monkeypatch.setattr(RunLog, "log_iteration", logged)
    assert ps.main([*SIX, "--runs-dir", str(runs), "--run-name", "ref"]) == 0  # the same command resumes
    assert timing_free(run) == timing_free(six_iteration_run)


def test_resuming_a_finished_run_sets_its_summary_aside_until_the_run_ends_again(tmp_path, monkeypatch, capsys):
    runs, logged = tmp_path / "runs", RunLog.log_iteration
    named = ["--task", "cartpole", "--runs-dir", str(runs), "--run-name", "a"]
    assert ps.main([*TINY, *named]) == 0  # 2 iterations: finished
    first = (runs / "a" / "summary.json").read_text()

    def log_then_stop(log, row, physics_ms):
        logged(log, row, physics_ms)
        if row["iteration"] == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(RunLog, "log_iteration", log_then_stop)
    assert ps.main(["--resume", str(runs / "a"), "--iterations", "4", "--no-progress"]) == 128 + signal.SIGTERM
    # interrupted while continuing: not finished, so no summary.json; the earlier one kept beside it
    assert not (runs / "a" / "summary.json").exists()
    assert (runs / "a" / "summary_ended_at_1.json").read_text() == first
    monkeypatch.setattr(RunLog, "log_iteration", logged)
    capsys.readouterr()
    assert ps.main([*tiny_run_flags(iterations=4), *named]) == 0  # the plain command resumes it, not "finished"
    assert "resuming" in capsys.readouterr().out
    assert json.loads((runs / "a" / "summary.json").read_text())["final"]["iteration"] == 3
    assert (runs / "a" / "summary_ended_at_1.json").read_text() == first
    # an unreadable summary is set aside all the same, under "unknown"
    (runs / "b").mkdir()
    (runs / "b" / "summary.json").write_text("{trunc")
    set_aside_summary(str(runs / "b"))
    assert os.listdir(runs / "b") == ["summary_ended_at_unknown.json"]


def test_range_and_choice_checks_name_the_first_bad_setting_and_pass_none():
    ranges = (("a", ">= 1", lambda v: v >= 1), ("b", ">= 1 (or None)", lambda v: v is None or v >= 1))
    ranges += (("c", "in (0, 1]", lambda v: 0 < v <= 1),)
    check_ranges(dict(a=1, b=None, c=1.0), ranges)  # None where the test allows it
    for settings, message in (
        (dict(a=0, b=0, c=2.0), "--a must be >= 1, got 0"),  # the first bad one, in table order
        (dict(a=1, b=0.5, c=0.5), "--b must be >= 1 (or None), got 0.5"),
        (dict(a=1, c=math.nan), "--c must be in (0, 1], got nan"),  # nan fails every comparison
        (dict(b=2, c=0.5), "--a must be >= 1, got None"),  # absent, and the test does not allow None
    ):
        with pytest.raises(ConfigError) as info:
            check_ranges(settings, ranges)
        assert str(info.value) == message
    choices = dict(obs=ps.OBS_MODES, franka_target=ps.FRANKA_TARGETS)
    check_choices(dict(obs="full", franka_target=None), choices, optional=("franka_target",))
    with pytest.raises(ConfigError) as info:
        check_choices(dict(task="walker"), dict(task=ps.TASKS))
    assert str(info.value) == f"unknown --task 'walker'; choose one of: {', '.join(ps.TASKS)}"
    # resolve_config applies them to an Args built in code (sweep.py), where tyro does not check
    with pytest.raises(ConfigError, match="^unknown --obs 'position'; choose one of: full, no-velocity$"):
        ps.resolve_config(ps.Args(obs="position"))
    with pytest.raises(ConfigError, match=r"^--gae-lambda must be in \[0, 1\], got 1.5$"):
        ps.resolve_config(ps.Args(gae_lambda=1.5))
    # None only where the setting may be unset; a batch below 1 is refused before cpu-long divides by it
    for args, message in (
        (ps.Args(obs=None), "unknown --obs None; choose one of: full, no-velocity"),
        (ps.Args(seed=None), "--seed must be an integer in [0, 2**63), got None"),
        (ps.Args(beta=10**400), f"--beta must be a finite number >= 0, got {10**400}"),
        (ps.Args(preset="cpu-long", num_envs=0, beta=-1.0), "--beta must be a finite number >= 0, got -1.0"),
        (ps.Args(preset="cpu-long", num_envs=0), "--num-envs must be >= 1, got 0"),
    ):
        with pytest.raises(ConfigError) as info:
            ps.resolve_config(args)
        assert str(info.value) == message


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--run-name", "../../escape"], "--run-name '../../escape': a run name is one folder name"),
        (["--run-name", "a/b"], "a run name is one folder name"),
        (["--run-name", ".."], "a run name is one folder name"),
        (["--seed", "-1"], "--seed must be an integer in [0, 2**63), got -1"),
    ],
)
def test_bad_run_name_or_seed_is_one_line_and_writes_nothing(flags, needle, tmp_path, capsys):
    runs = tmp_path / "deep" / "runs"
    assert ps.main(["--task", "cartpole", *TINY, "--runs-dir", str(runs), *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0]
    assert not (tmp_path / "deep").exists() and not (tmp_path / "escape").exists()


@pytest.mark.parametrize("iterations", ["1", "6"])
def test_resume_with_a_budget_the_run_has_done_is_refused_and_changes_nothing(
    six_iteration_run, tmp_path, capsys, iterations
):
    run = tmp_path / "ref"
    shutil.copytree(six_iteration_run, run)
    before = file_digests(run)
    argv = [*SIX[: SIX.index("--iterations")], *SIX[SIX.index("--iterations") + 2 :]]  # the run's flags but its budget
    assert ps.main([*argv, "--iterations", iterations, "--resume", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the run has done 6 iterations; give --iterations above 6" in err[0]
    assert file_digests(run) == before


@pytest.mark.parametrize("how", ["--resume", "the same command"])
def test_a_run_stopped_before_its_summary_is_finished_without_training(six_iteration_run, tmp_path, capsys, how):
    # a kill after the last checkpoint, during the test-bank replay: every checkpoint and log, no summary.json
    run = tmp_path / "ref"
    shutil.copytree(six_iteration_run, run)
    os.remove(run / "summary.json")
    before = file_digests(run)
    where = ["--resume", str(run)] if how == "--resume" else ["--runs-dir", str(tmp_path), "--run-name", "ref"]
    assert ps.main([*SIX, *where]) == 0
    assert "the run trains on" not in capsys.readouterr().out
    after = {k: v for k, v in file_digests(run).items() if k in before or k == "summary.json"}  # (and an event file)
    assert after.pop("summary.json") and after == before  # no iteration trained: logs and checkpoints as they were
    assert timing_free(run) == timing_free(six_iteration_run)  # the summary the uninterrupted run wrote, test bank too


def test_a_runs_dir_where_no_file_can_be_made_is_one_line(tmp_path, capsys):
    if not os.path.isdir("/proc"):
        pytest.skip("no /proc")
    for folder in ("/proc/x", "/proc/x/y"):  # root passes os.access there; creating a file is the check
        assert ps.main(["--task", "cartpole", *TINY, "--runs-dir", folder]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "/proc is not writable, so the folder cannot be created" in err[0]


def test_choices_are_listed_sorted_without_none(capsys):
    with pytest.raises(SystemExit):
        parse_cli(ps.Args, ["--task", "humanoyd"])
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        "error: invalid choice 'humanoyd' for argument '--task'. Expected one of: acrobot, cartpole, double_cartpole, "
        "franka, humanoid, pendubot, quadcopter."
    ]


def test_resume_takes_the_runs_own_settings(six_iteration_run, tmp_path):
    run = tmp_path / "ref"
    shutil.copytree(six_iteration_run, run)
    # no task, scale or net flags: the run's config says them; only the budget and the runtime flags are given
    runtime = ["--no-progress", "--sim-threads", "1", "--torch-threads", "1"]
    assert ps.main(["--resume", str(run), "--iterations", "8", *runtime]) == 0
    cfg = json.load(open(run / "config.json"))
    assert cfg == dict(json.load(open(six_iteration_run / "config.json")), iterations=8)
    metrics, _, _ = timing_free(run)
    assert [int(r[0]) for r in metrics[1:]] == list(range(8)) and metrics[:7] == timing_free(six_iteration_run)[0]


def test_compile_trains_as_eager_to_rounding(tmp_path):
    # --compile (the rollout's policy forward and the minibatch loss through torch.compile): its own config and run
    # name, and the eager run's metrics to rounding over two iterations (same draws, fused float32 arithmetic)
    rows = {}
    for flags in ([], ["--compile", "True"]):
        out = run_cli("--task", "cartpole", "--runs-dir", str(tmp_path), *TINY, *flags)
        assert out.returncode == 0, out.stderr
        (run_dir,) = [d for d in glob.glob(str(tmp_path / "*")) if d not in rows]
        rows[run_dir] = list(csv.DictReader(open(os.path.join(run_dir, "metrics.csv"))))
    (eager_dir, eager), (compiled_dir, compiled) = rows.items()
    assert "compile" not in json.load(open(os.path.join(eager_dir, "config.json")))
    assert json.load(open(os.path.join(compiled_dir, "config.json")))["compile"] is True
    assert len(eager) == len(compiled) == 2
    for a, b in zip(eager, compiled):
        for key in ("mean_r0", "policy_loss", "value_loss", "entropy", "kl", "action_std"):
            assert float(b[key]) == pytest.approx(float(a[key]), rel=1e-3, abs=1e-6), key


def test_help_names_the_preset_value_each_none_stands_for():
    # every Args field a preset fills says, in its docstring (its --help), the CPU and paper values and each task's
    # override, as the PRESETS table has them
    import ast

    tree = ast.parse(open(os.path.join(ROOT, "ppo_stabilize.py")).read())
    args = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Args")
    docs = {}
    for field, doc in zip(args.body, args.body[1:]):
        if isinstance(field, ast.AnnAssign) and isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant):
            docs[field.target.id] = " ".join(doc.value.value.split())
    text = lambda v: " ".join(map(str, v)) if isinstance(v, tuple) else str(v)  # noqa: E731
    for key in ps.CPU_PRESET:
        assert f"cpu {text(ps.CPU_PRESET[key])}" in docs[key], key
        assert f"paper {text(ps.PAPER_PRESET[key])}" in docs[key], key
        for task, (cpu, paper) in ps.TASK_PRESETS.items():
            for overrides in (cpu, paper):
                if key in overrides and overrides[key] != ps.CPU_PRESET[key]:
                    assert f"{task} {text(overrides[key])}" in docs[key], (key, task)
    assert {t: (ps.TASKS[t].cpu_preset, ps.TASKS[t].paper_preset) for t in ps.TASKS} == ps.TASK_PRESETS


# --- the experiment's decisions, as train() takes them ---
def test_train_logs_the_experiments_tags_and_keeps_the_best_evaluation_as_best_pt(six_iteration_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    scalars = set(EventAccumulator(str(six_iteration_run)).Reload().Tags()["scalars"])
    tags = set(ps.ITERATION_TAGS.values()) | set(ps.EVALUATION_TAGS.values())
    assert scalars <= tags  # nothing logged under a tag the experiment does not name
    always = {t for k, t in ps.ITERATION_TAGS.items() if not k.startswith("mean_")}  # means: NaN without an episode
    assert always | set(ps.EVALUATION_TAGS.values()) <= scalars
    evaluations = [json.loads(line) for line in (six_iteration_run / "eval.jsonl").read_text().splitlines()]
    best = None
    for e in evaluations:  # the rule of best.pt: highest dwell, then success rate; a tie keeps the earlier one
        best = e if best is None or (e["dwell"], e["success_rate"]) > (best["dwell"], best["success_rate"]) else best
    saved = torch.load(six_iteration_run / "checkpoints" / "best.pt", map_location="cpu", weights_only=False)
    assert saved["iteration"] == best["iteration"] and saved["best"]["dwell"] == best["dwell"]


def test_tagged_leaves_out_a_mean_over_no_episode():
    row = dict(mean_return=float("nan"), mean_episode_r0=1.5, policy_loss=float("nan"), kl=0.25)
    tags = dict(mean_return="train/mean_return", mean_episode_r0="train/mean_episode_r0", policy_loss="loss/p", kl="k")
    # an episode mean over no episode is left out; any other value is logged, a NaN loss too (it should be seen)
    assert set(ps.tagged(row, tags)) == {"train/mean_episode_r0", "loss/p", "k"}


def test_runtime_flags_are_no_part_of_the_config():
    args = parse_cli(ps.Args, ["--task", "cartpole", "--torch-threads", "1", "--runs-dir", "elsewhere"])
    run = ps.Runtime.of(args)
    assert run.torch_threads == 1 and os.path.isabs(run.runs_dir) and run.runs_dir.endswith("elsewhere")
    assert set(ps.RUNTIME_FIELDS) == {f.name for f in dataclasses.fields(ps.Runtime)}
    assert not set(ps.RUNTIME_FIELDS) & {f.name for f in dataclasses.fields(ps.Config)}
    assert ps.resolve_config(args) == ps.resolve_config(parse_cli(ps.Args, ["--task", "cartpole"]))
