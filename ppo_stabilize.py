# ppo_stabilize.py: PPO (rsl_rl semantics) on MuJoCo stabilization tasks with zeroth-order rewards.
#
# Reproduces Sections 4-5 of "Sufficiency of Zeroth-Order Reward Shaping for Policy Gradient in
# Stabilization Control" (ICLR 2027): the reward family r_beta = r0(q) - beta * min(e_v(v), c) of Table 1,
# the success predicates of Table 4, the evaluation metrics of eq. 7 and the PPO settings of Tables 5-6.
#
#   python ppo_stabilize.py                                 # Cartpole, beta = 0, CPU preset
#   python ppo_stabilize.py --task pendubot --beta 1 --velocity-cap 4
#   python ppo_stabilize.py --task acrobot --obs no-velocity
#   python ppo_stabilize.py --task cartpole --preset paper --device cuda
#
# Layout, top to bottom: Args -> task table (Tables 1 and 4) -> batched MuJoCo environment (gymnasium VectorEnv)
# -> agent (actor, critic, observation normalizer) -> PPO (GAE, losses, adaptive-KL schedule) -> evaluation (eq. 7)
# -> configuration and run folder -> training loop -> main. What is not the experiment (CLI errors and checks,
# run-folder plumbing, checkpoints and exact resume, thread pools, logs, video, statistics of records) is in
# stabilize_utils/.
import dataclasses
import hashlib
import json
import math
import os
import signal
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Literal, NamedTuple, Optional, Tuple, get_args

import gymnasium as gym
import mujoco
import numpy as np
import torch
import torch.nn as nn

from stabilize_utils import ASSETS, checkpoints
from stabilize_utils.arrays import (
    Array,
    PhysState,
    constant_like,
    einsum,
    matrix_to_quat,
    namespace,
    quat_to_matrix,
    to_numpy,
    zeros_like,
)
from stabilize_utils.checkpoints import LoopState, checkpoint_state, clear_run_logs, resume_from
from stabilize_utils.cli import ConfigError, parse_cli, real_path, torch_device
from stabilize_utils.config_checks import check_arguments, check_config
from stabilize_utils.numerics import machine_description
from stabilize_utils.panda import PANDA_DEFAULT, PANDA_LIMITS, PANDA_MAX_SPEED, panda_hand_pose
from stabilize_utils.provenance import provenance
from stabilize_utils.run_folder import (
    StopRequest,
    atomic_write_json,
    latest_checkpoint,
    lock_run_folder,
    prepare_run_folder,
    print_summary,
)
from stabilize_utils.run_log import RunLog
from stabilize_utils.statistics import (
    RULE_DWELL,
    RULE_SUCCESS,
    STOP_WINDOW,
    is_better_evaluation,
    median_of_last,
    meets_rule,
    run_statistics,
)
from stabilize_utils.threads import PhysicsThreads, torch_threads_for
from stabilize_utils.video import capture_videos

SELECTION_BANK_SEED = 20270101  # one fixed seed: the selection bank is identical across runs, betas and training seeds
TEST_BANK_SEED = 20270102  # the held-out test bank: same distribution and size, another seed; never selected on
# the choices of the CLI, as types: --help lists them and tyro refuses anything else (TASKS etc. must match them)
TaskName = Literal["acrobot", "pendubot", "cartpole", "double_cartpole", "quadcopter", "franka", "humanoid"]
FrankaTarget = Literal["full", "partial"]
ObsMode = Literal["full", "no-velocity"]
Preset = Literal["cpu", "paper", "cpu-long"]
SimBackend = Literal["mujoco", "warp"]
Activation = Literal["elu", "lrelu", "relu", "tanh"]
OBS_MODES, PRESETS = get_args(ObsMode), get_args(Preset)


@dataclass
class Args:
    # --- experiment ---
    task: TaskName = "cartpole"
    """task (the rows of TASKS: Tables 1 and 4)"""
    franka_target: Optional[FrankaTarget] = None
    """Franka Reach reward variant (Fig. 6): 'full' (joint error e_q; the default) or 'partial' (hand orientation
    error d_R instead); only with --task franka"""
    beta: float = 0.0
    """velocity-penalty weight beta in r_beta = r0 - beta * min(e_v, c) (Table 1); must be >= 0"""
    velocity_cap: Optional[float] = None
    """cap c on the velocity error, e_v^(c) = min(e_v, c) (eq. 3 / generic_velocity_cap); None = uncapped"""
    obs: ObsMode = "full"
    """policy observation: 'full' (configuration + velocities) or 'no-velocity' (every velocity removed)"""
    speed_limit: Optional[float] = None
    """planar tasks only: clamp of the hinge speeds in rad/s after every control step (None: the task's 20; the
    cart's 10 m/s stays); a physics sensitivity check, part of the run's config and name"""
    cart_damping: Optional[float] = None
    """cartpole and double_cartpole only: viscous damping of the cart's slider in N s/m (None: the MJCF's 0; Isaac
    Lab's cartpole drive has 10); part of the run's config and name"""
    preset: Preset = "cpu"
    """'cpu': per-task settings sized for 2 CPU cores; 'paper': exactly Tables 5-6 (4096 envs x 600 steps);
    'cpu-long': the cpu preset with a budget of 3e8 env steps, stopped early by --stop-success/--stop-dwell
    (the long runs of the hardest tasks)"""
    seed: int = 0
    """seed of torch, of the training environments' initial states and of the minibatch order"""
    sim: SimBackend = "mujoco"
    """physics backend: 'mujoco' (MuJoCo's C library on CPU threads, float64: every committed result) or 'warp'
    (MuJoCo Warp, float32, on --device: a GPU for the paper's budget, or Warp's CPU device for tests;
    ppo_stabilize_warp.py); part of the run's config and name when not 'mujoco'"""
    device: str = "cpu"
    """torch device for networks and rollout storage ('cpu', 'cuda', 'cuda:1'); with --sim warp also the physics'"""
    deterministic: Optional[bool] = None
    """--sim warp only: 'True' runs MuJoCo Warp's deterministic mode, so that the physics of a GPU run repeats from
    run to run (docs/ppo_stabilize.md, Warp backend); part of the run's config and name when set"""
    compile_env: Optional[bool] = None
    """--sim warp only: 'True' runs the step after the physics (observation, reward, success, autoresets) through
    torch.compile (the same numbers to float32 rounding); part of the run's config and name when set"""
    compile: Optional[bool] = None
    """'True' runs the rollout's policy forward and the PPO minibatch loss (and its backward) through torch.compile,
    as LeanRL does, and with --sim warp the env's step after the physics too (--compile-env); the same algorithm,
    numbers equal to rounding, not bit for bit; part of the run's config and name when set"""
    run_name: Optional[str] = None
    """run folder name under --runs-dir; default: task, beta, cap, obs, preset, seed and a hash of the config"""
    runs_dir: str = "runs"
    """parent folder of run folders"""
    resume: Optional[str] = None
    """continue a run: its folder or one of its checkpoint files (.pt); the run's own settings are taken, and only
    --iterations (above what it has done) and --sim may be given besides the runtime flags"""
    progress: bool = True
    """show a progress bar (iteration, SPS, return, last eval)"""
    capture_video: bool = False
    """when training ends, render the deterministic policy of the final and of the best checkpoint on the first
    bank states to <run>/videos/{final,best}_it<iteration>.mp4 (play.py, headless EGL; about a minute each) and log
    a filmstrip of each to TensorBoard (video/final, video/best)"""
    sim_threads: Optional[int] = None
    """threads of the MuJoCo physics call (the calling one included); None = all CPU cores"""
    torch_threads: Optional[int] = None
    """torch intra-op threads; None = all CPU cores"""

    # --- scale (None = the preset's value, PRESETS below: cpu / paper, per-task overrides after a colon) ---
    num_envs: Optional[int] = None
    """parallel environments (None: cpu 128, paper 4096)"""
    num_steps: Optional[int] = None
    """rollout steps per environment per PPO iteration (None: cpu 600, paper 600)"""
    iterations: Optional[int] = None
    """PPO iterations (None: cpu 300: acrobot 300, pendubot 400, cartpole 200, double_cartpole 600, quadcopter 400,
    franka 300, humanoid 500; paper 2300: humanoid 1500; cpu-long: 3e8 env steps over the batch)"""
    checkpoint_interval: Optional[int] = None
    """checkpoint + evaluation every this many iterations and at the last (None: cpu 10: humanoid 20; paper 150)"""
    hidden: Optional[Tuple[int, ...]] = None
    """hidden widths of the actor and of the critic, e.g. --hidden 64 64 (None: cpu 64 64: humanoid 128 128; paper
    256 256 256: humanoid 400 200 100)"""
    activation: Optional[Activation] = None
    """hidden activation (None: cpu elu; paper lrelu: humanoid elu)"""
    eval_bank_size: Optional[int] = None
    """number of fixed initial states in the selection bank and in the test bank (None: the task's, 128 as the
    paper)"""
    stop_success: Optional[float] = None
    """end the run once the median success rate of the last 10 evaluations reaches this and their median dwell
    --stop-dwell (None: the preset's; only cpu-long has one: 0.9)"""
    stop_dwell: Optional[float] = None
    """dwell in seconds of the stopping rule (None: the preset's; cpu-long: 5.0)"""

    # --- PPO (rsl_rl semantics, Tables 5-6; None = preset value) ---
    learning_rate: Optional[float] = None
    """initial Adam learning rate, then adapted by the KL schedule (None: cpu 0.001; paper 0.001: humanoid 0.0001)"""
    desired_kl: Optional[float] = None
    """target KL of the adaptive learning-rate schedule (None: cpu 0.01; paper 0.01: humanoid 0.008)"""
    init_std: Optional[float] = None
    """initial state-independent action std, learned (None: cpu 0.7; paper 0.7: humanoid 1.0)"""
    entropy_coef: Optional[float] = None
    """entropy bonus coefficient (None: cpu 0.005: quadcopter 0.0, humanoid 0.0; paper 0.005: humanoid 0.0)"""
    action_clip: Optional[float] = None
    """clip actions sent to the simulator to [-x, x] (Table 5 runner action clipping) (None: cpu None: humanoid
    1.0; paper None: humanoid 1.0)"""
    gamma: float = 0.99
    """discount"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_param: float = 0.2
    """PPO ratio clip epsilon, also the value-clip range"""
    epochs: int = 5
    """learning epochs per rollout"""
    minibatches: int = 4
    """minibatches per epoch"""
    value_loss_coef: float = 1.0
    """value-loss coefficient"""
    max_grad_norm: float = 1.0
    """gradient-norm clip, applied to actor and critic parameters separately (rsl_rl v4+)"""


# ----------------------------------------------------------------------------------------------------------------
# Presets: what a None of Args stands for. The CPU preset shared by all tasks (sized for 2 cores), Tables 5-6's
# shared column, then each task's overrides of both; how the CPU preset differs from Tables 5-6 and which seeds chose
# each value: docs/ppo_stabilize.md (Presets; Implementation details 1-3). tests/test_ppo_stabilize.py checks that
# --help names each of these values.
# fmt: off
CPU_PRESET = dict(num_envs=128, num_steps=600, iterations=300, checkpoint_interval=10, hidden=(64, 64),
                  activation="elu", learning_rate=1e-3, desired_kl=0.01, init_std=0.7, entropy_coef=0.005,
                  action_clip=None)
PAPER_PRESET = dict(num_envs=4096, num_steps=600, iterations=2300, checkpoint_interval=150, hidden=(256, 256, 256),
                    activation="lrelu", learning_rate=1e-3, desired_kl=0.01, init_std=0.7, entropy_coef=0.005,
                    action_clip=None)
TASK_PRESETS: Dict[str, Tuple[dict, dict]] = {  # task: (overrides of CPU_PRESET, overrides of PAPER_PRESET)
    "acrobot": (dict(iterations=300), {}),
    "pendubot": (dict(iterations=400), {}),
    "cartpole": (dict(iterations=200), {}),
    "double_cartpole": (dict(iterations=600), {}),
    # quadcopter: entropy 0, Isaac Lab's runner value (docs/ppo_stabilize.md, Implementation details 2)
    "quadcopter": (dict(iterations=400, entropy_coef=0.0), {}),
    "franka": (dict(iterations=300), {}),
    # humanoid: its CPU-preset overrides, then Tables 5-6's humanoid column
    "humanoid": (dict(iterations=500, checkpoint_interval=20, hidden=(128, 128), entropy_coef=0.0, action_clip=1.0),
                 dict(iterations=1500, hidden=(400, 200, 100), activation="elu", learning_rate=1e-4,
                      desired_kl=0.008, init_std=1.0, entropy_coef=0.0, action_clip=1.0)),
}
# fmt: on
# cpu-long: the CPU preset run to LONG_BUDGET_STEPS env steps, or until the median of the last STOP_WINDOW
# evaluations is inside LONG_STOP (Acrobot and the double cart pendulum at beta = 0, whose CPU-preset budget ends while
# they still improve)
LONG_BUDGET_STEPS = 300_000_000
LONG_STOP = dict(stop_success=RULE_SUCCESS, stop_dwell=RULE_DWELL)

# ----------------------------------------------------------------------------------------------------------------
# Task table (Tables 1 and 4). One row per task; rewards and predicates are batched functions of the post-step
# physics state, written once for both backends through the array API: numpy float64 arrays (--sim mujoco) or
# torch float32 tensors (--sim warp, ppo_stabilize_warp.py). Tasks with targets (quadcopter, Franka, humanoid) use
# `goal`; tasks with contacts or position servos only change their MJCF and their row.


def e_c(theta: Array) -> Array:
    # Table 1: angular error e_c(theta) = 1 - cos(theta)
    return 1.0 - namespace(theta).cos(theta)


def wrap_angle(theta: Array) -> Array:
    """Angle in [-pi, pi]; exact (no rounding) for angles already in range."""
    return theta - 2.0 * math.pi * namespace(theta).round(theta / (2.0 * math.pi))


@dataclass(frozen=True)
class Task:
    name: str
    xml: str  # file in assets/
    control_hz: float  # policy rate; the MJCF timestep sets the number of physics substeps
    # the formulas of a post-step state, batched; `features` is what the other three share (the hand pose, the torso
    # frame, ...), computed once per step and passed to them
    features: Callable[[PhysState], Any]
    observation: Callable[[PhysState, Any, bool], Array]  # (state, features, with_velocity) -> obs
    reward: Callable[[PhysState, Any], Tuple[Array, Array]]  # (state, features) -> (r0, e_v), Table 1
    conditions: Callable[[PhysState, Any], Dict[str, Array]]  # Table 4's conditions; C_{i,t} is their conjunction
    # (rng, n) -> (qpos, qvel, goal); rng: a numpy Generator (float64 arrays) or a TorchGenerator (its tensors)
    sample_initial: Callable[[Any, int], Tuple[Array, Array, Array]]
    cpu_preset: Dict[str, object]  # per-task overrides of CPU_PRESET
    episode_steps: int = 600  # control steps per episode (time-out)
    eval_bank_size: int = 128  # the paper's (640 for the humanoid)
    goal_dim: int = 0  # size of the per-episode target (`goal`)
    terminated: Optional[Callable[[PhysState], Array]] = None  # None: no termination (time-outs only)
    speed_limit: Optional[np.ndarray] = None  # per-dof |qvel| clamp after each control step (PhysX-style max speed)
    reported_conditions: Tuple[str, ...] = ()  # conditions whose occupancies evaluation reports (Fig. 6: P_pR, P_v)
    observation_uses_features: bool = True  # False: observation ignores them (Franka), and observe() skips them
    # reward of a terminating step per unit of 1 / (1 - gamma): the step's reward is replaced by
    # fall_reward_rate / (1 - gamma), the value of paying fall_reward_rate for ever (see humanoid_task)
    fall_reward_rate: float = 0.0
    paper_preset: Dict[str, object] = dataclasses.field(default_factory=dict)  # per-task overrides of PAPER_PRESET
    hinge_dofs: Tuple[int, ...] = ()  # planar tasks: the dofs whose clamp --speed-limit sets
    cart_dof: Optional[int] = None  # cart tasks: the slider's dof, damped by --cart-damping
    cart_damping: float = 0.0  # viscous damping (N s/m) set on the slider's dof when the env loads the model

    def observe(self, s: PhysState, with_velocity: bool) -> Array:
        return self.observation(s, self.features(s) if self.observation_uses_features else None, with_velocity)

    def reward_terms(self, s: PhysState) -> Tuple[Array, Array]:
        return self.reward(s, self.features(s))

    def success(self, s: PhysState) -> Array:
        return conjunction(self.conditions(s, self.features(s)))

    def step_outcome(self, s: PhysState, features=None):
        """r0 and e_v (Table 1), the success predicate C_{i,t} (Table 4) and the reported conditions (None for a
        task without) of post-step states: what both backends' step reports. `features`: task.features(s), if the
        caller has it."""
        features = self.features(s) if features is None else features
        r0, e_v = self.reward(s, features)
        conditions = self.conditions(s, features)
        reported = {name: conditions[name] for name in self.reported_conditions} or None
        return r0, e_v, conjunction(conditions), reported

    def shaped_reward(self, r0: Array, e_v: Array, terminated: Array, beta: float, velocity_cap, gamma: float):
        """The training reward of both backends: r_beta,c = r0 - beta * min(e_v, c) (Table 1, eq. 3; no cap:
        velocity_cap None), and a terminating step pays fall_reward_rate / (1 - gamma) instead."""
        xp = namespace(e_v)
        e_v_used = e_v if velocity_cap is None else xp.clip(e_v, None, velocity_cap)
        reward = r0 - beta * e_v_used
        if self.terminated is None:  # time-outs only: no step terminates
            return reward
        return xp.where(terminated, constant_like(reward, self.fall_reward_rate / (1.0 - gamma)), reward)


def conjunction(conditions: Dict[str, Array]) -> Array:
    """C_{i,t}: every named condition of Table 4 holds."""
    success, *others = conditions.values()
    for condition in others:
        success = success & condition
    return success


def planar_absolute_angles(qpos: Array, first_hinge: int, n_links: int) -> Array:
    """(N, n_links) absolute link angles of a planar task: theta1, theta2a = theta1 + theta2, ... (0 upright)."""
    return namespace(qpos).cumulative_sum(qpos[:, first_hinge : first_hinge + n_links], axis=1)


def planar_conditions(angles: Array, qvel: Array) -> Tuple[Array, Array]:
    """Table 4's conditions of a planar task: (N, n_links) absolute angles within 0.15 rad of upright, (N, nv) joint
    speeds (cart included) under 0.5; C is the conjunction of all of them (analysis/hold_diagnosis.py splits it)."""
    xp = namespace(qvel)
    return xp.abs(wrap_angle(angles)) < 0.15, xp.abs(qvel) < 0.5


def planar_task(name: str, xml: str, n_links: int, cart: bool, r0_offset: float, cpu_preset) -> Task:
    """The four planar swing-ups. qpos = [cart x]? + [theta1, theta2 (relative)]?; 0 is upright, pi hangs down.
    Joint speeds are clamped (20 rad/s, 10 m/s): with no damping, pumping would otherwise spin the links up without
    bound (hundreds of rad/s within an episode). The clamp is far outside the success set (0.5 rad/s), so it adds no
    dissipation near the target (the paper's Assumption 1)."""
    first_hinge = 1 if cart else 0

    def features(s: PhysState):
        return planar_absolute_angles(s.qpos, first_hinge, n_links)

    def observation(s: PhysState, angles, with_velocity: bool):
        xp, hinge = namespace(s.qpos), s.qpos[:, first_hinge:]
        parts = ([s.qpos[:, :1]] if cart else []) + [xp.cos(hinge), xp.sin(hinge)]  # wrap-safe angles
        if with_velocity:
            parts.append(s.qvel)
        return xp.concat(parts, axis=1)

    def reward(s: PhysState, angles):
        # Table 1: r0 = offset - 3 * sum_i e_c(absolute angle i); e_v = sum of squared joint velocities
        # (acrobot/pendubot: th1'^2 + th2'^2; cartpole: v_c^2 + th'^2; double cart: v_c^2 + th1'^2 + th2'^2)
        xp = namespace(s.qpos)
        return r0_offset - 3.0 * xp.sum(e_c(angles), axis=1), xp.sum(xp.square(s.qvel), axis=1)

    def conditions(s: PhysState, angles):
        xp = namespace(s.qpos)
        angles_ok, speeds_ok = planar_conditions(angles, s.qvel)  # Table 4
        return {"angles": xp.all(angles_ok, axis=1), "speeds": xp.all(speeds_ok, axis=1)}

    def sample_initial(rng, n: int):
        # swing-up starts: near hanging down (theta1 = pi), angles and velocities ~ U(-0.2, 0.2), cart x ~ U(-0.5, 0.5)
        nq = n_links + first_hinge
        qpos = rng.uniform(-0.2, 0.2, size=(n, nq))
        qpos[:, first_hinge] += math.pi
        if cart:
            qpos[:, 0] = rng.uniform(-0.5, 0.5, size=n)
        qvel = rng.uniform(-0.2, 0.2, size=(n, nq))
        return qpos, qvel, zeros_like(qpos, (n, 0))

    return Task(
        name=name,
        xml=xml,
        control_hz=60.0,
        features=features,
        observation=observation,
        reward=reward,
        conditions=conditions,
        sample_initial=sample_initial,
        cpu_preset=cpu_preset,
        speed_limit=np.array([10.0] * cart + [20.0] * n_links),  # m/s, rad/s
        hinge_dofs=tuple(range(first_hinge, first_hinge + n_links)),
        observation_uses_features=False,
        cart_dof=0 if cart else None,
    )


def geodesic_angle(rot_a: Array, rot_b: Array) -> Array:
    """Rotation angle of rot_a^T rot_b in [0, pi]: the geodesic orientation distance d_R (Table 4)."""
    cos = (einsum("nij,nij->n", rot_a, rot_b) - 1.0) / 2.0
    return namespace(cos).acos(namespace(cos).clip(cos, -1.0, 1.0))


def quadcopter_task(cpu_preset) -> Task:
    """Isaac-Quadcopter-Direct-v0 on MuJoCo (assets/quadcopter.xml): fly from (0, 0, 0.5) to a goal and hover there.
    qpos = [p (3), quat (4)], qvel = [world linear velocity, body angular velocity]; goal = target position (3).
    Its observation: Isaac Lab's (body-frame linear and angular velocity, projected gravity, goal in the body frame)
    plus the body x axis in the world frame (the heading: yaw observable at the goal, where the goal vector vanishes).
    The target orientation q* is the start attitude (level, yaw 0), so e_R = 1 - qw^2 covers yaw too. Why both:
    docs/ppo_stabilize.md, Implementation details 2 and 7."""

    def body_frame(s: PhysState):
        rot = quat_to_matrix(s.qpos[:, 3:7])
        v_body = einsum("nji,nj->ni", rot, s.qvel[:, :3])  # R^T v
        return rot, v_body, s.qvel[:, 3:6]

    def observation(s: PhysState, frame, with_velocity: bool):
        rot, v_body, omega = frame
        gravity_body = -rot[:, 2, :]  # R^T (0, 0, -1)
        heading = rot[:, :, 0]  # body x axis in the world frame: the yaw that e_R penalizes (not in Isaac Lab's obs)
        goal_body = einsum("nji,nj->ni", rot, s.goal - s.qpos[:, :3])
        parts = ([v_body, omega] if with_velocity else []) + [gravity_body, heading, goal_body]
        return namespace(rot).concat(parts, axis=1)

    def reward(s: PhysState, frame):
        # Table 1: r0 = 1 - 3 tanh(d_p / 0.8) - e_R, e_R = 1 - (q . q*)^2; e_v = ||v_body||^2
        xp, (_, v_body, _) = namespace(s.qpos), frame
        d_p = xp.linalg.vector_norm(s.goal - s.qpos[:, :3], axis=1)
        e_rot = 1.0 - xp.square(s.qpos[:, 3])  # q* = (1, 0, 0, 0): q . q* = qw
        return 1.0 - 3.0 * xp.tanh(d_p / 0.8) - e_rot, xp.sum(xp.square(v_body), axis=1)

    def conditions(s: PhysState, frame):
        # Table 4: d_p < 0.10 m, ||v_body|| < 0.20 m/s, ||omega_body|| < 0.30 rad/s, tilt < 0.15 rad
        xp, (rot, v_body, omega) = namespace(s.qpos), frame
        return {
            "position": xp.linalg.vector_norm(s.goal - s.qpos[:, :3], axis=1) < 0.10,
            "speed": xp.linalg.vector_norm(v_body, axis=1) < 0.20,
            "spin": xp.linalg.vector_norm(omega, axis=1) < 0.30,
            "tilt": xp.acos(xp.clip(rot[:, 2, 2], -1.0, 1.0)) < 0.15,
        }

    def sample_initial(rng, n: int):
        # Isaac Lab: start at rest at (0, 0, 0.5), level; goal xy ~ U(-2, 2) m, z ~ U(0.5, 1.5) m
        goal_xy, goal_z = rng.uniform(-2.0, 2.0, (n, 2)), rng.uniform(0.5, 1.5, (n, 1))
        xp, goal = namespace(goal_xy), namespace(goal_xy).concat([goal_xy, goal_z], axis=1)
        qpos = xp.tile(constant_like(goal, [[0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]]), (n, 1))
        return qpos, zeros_like(goal, (n, 6)), goal

    return Task(
        name="quadcopter",
        xml="quadcopter.xml",
        control_hz=50.0,
        goal_dim=3,
        features=body_frame,
        observation=observation,
        reward=reward,
        conditions=conditions,
        sample_initial=sample_initial,
        cpu_preset=cpu_preset,
        # PhysX-style velocity limits (10 m/s, 40 rad/s per component): the 0.01 N m moments give 400 rad/s^2,
        # so random actions would otherwise spin the body up until the integrator fails
        speed_limit=np.array([10.0] * 3 + [40.0] * 3),
    )


def franka_task(target: str, cpu_preset) -> Task:
    """Isaac-Reach-Franka-v0 on MuJoCo (assets/franka.xml), as the paper's Full / Partial variants (Fig. 6).
    A target posture q* is sampled in the joint limits; its hand pose (stabilize_utils.panda) is the target pose, so
    both variants share targets and observation [q, qdot, target position, target quaternion, q*]; they differ
    only in r0: 'full' penalizes the joint error e_q, 'partial' the hand orientation error d_R.
    goal = [q* (7), target position (3), target quaternion (4)]."""

    def hand_errors(s: PhysState):
        pos, rot = panda_hand_pose(s.qpos)
        d_p = namespace(pos).linalg.vector_norm(pos - s.goal[:, 7:10], axis=1)
        d_rot = geodesic_angle(rot, quat_to_matrix(s.goal[:, 10:14]))
        return d_p, d_rot

    def observation(s: PhysState, hand_errors, with_velocity: bool):
        parts = [s.qpos] + ([s.qvel] if with_velocity else []) + [s.goal[:, 7:14], s.goal[:, :7]]
        return namespace(s.qpos).concat(parts, axis=1)

    def reward(s: PhysState, hand_errors):
        # Table 1 / eqs. of Fig. 6: Full r0 = 1 - 3 tanh(d_p / 0.8) - 3 e_q, e_q = sqrt(mean_j (q_j - q*_j)^2);
        # Partial r0 = 1 - 3 tanh(d_p / 0.8) - 3 d_R / pi; e_v = ||qdot||^2
        xp, (d_p, d_rot) = namespace(s.qpos), hand_errors
        if target == "full":
            config_error = xp.sqrt(xp.mean(xp.square(s.qpos - s.goal[:, :7]), axis=1))
        else:
            config_error = d_rot / math.pi
        return 1.0 - 3.0 * xp.tanh(d_p / 0.8) - 3.0 * config_error, xp.sum(xp.square(s.qvel), axis=1)

    def conditions(s: PhysState, hand_errors):
        # Table 4: C_p (d_p < 0.05 m), C_R (d_R < 0.20 rad), C_v (||qdot|| < 0.25 rad/s); Fig. 6: P_pR, P_v
        d_p, d_rot = hand_errors
        return {"P_pR": (d_p < 0.05) & (d_rot < 0.20), "P_v": namespace(d_p).linalg.vector_norm(s.qvel, axis=1) < 0.25}

    def sample_initial(rng, n: int):
        # start: Isaac Lab's reset_joints_by_scale, q = q_default * U(0.5, 1.5) clamped to the limits, at rest.
        # target posture: q_default + U(-0.5, 0.5) rad per joint, joint 7 (hand yaw) over its whole range (Isaac Lab
        # samples the hand yaw in [-pi, pi]); all within the limits minus 0.05 rad.
        scale = rng.uniform(0.5, 1.5, (n, 7))
        xp, c = namespace(scale), lambda value: constant_like(scale, value)
        qpos = xp.clip(c(PANDA_DEFAULT) * scale, c(PANDA_LIMITS[:, 0]), c(PANDA_LIMITS[:, 1]))
        lo, hi = PANDA_LIMITS[:, 0] + 0.05, PANDA_LIMITS[:, 1] - 0.05
        q_target = xp.clip(c(PANDA_DEFAULT) + rng.uniform(-0.5, 0.5, (n, 7)), c(lo), c(hi))
        q_target[:, 6] = rng.uniform(float(lo[6]), float(hi[6]), n)
        pos, rot = panda_hand_pose(q_target)
        return qpos, zeros_like(scale, (n, 7)), xp.concat([q_target, pos, matrix_to_quat(rot)], axis=1)

    return Task(
        name="franka",
        xml="franka.xml",
        control_hz=30.0,
        goal_dim=14,
        features=hand_errors,
        observation=observation,
        reward=reward,
        conditions=conditions,
        sample_initial=sample_initial,
        speed_limit=PANDA_MAX_SPEED,
        cpu_preset=cpu_preset,
        reported_conditions=("P_pR", "P_v"),
        observation_uses_features=False,
    )


def pseudo_huber(x: Array) -> Array:
    """sqrt(1 + x^2) - 1: quadratic near 0, linear far away."""
    return namespace(x).sqrt(1.0 + namespace(x).square(x)) - 1.0


def logistic(x: Array) -> Array:
    return 0.5 * (1.0 + namespace(x).tanh(0.5 * x))  # sigma(x) = 1 / (1 + e^-x), overflow-free


HUMANOID_FALL_HEIGHT = 0.8  # m, torso height below which the humanoid has fallen (Isaac Lab's termination_height)
HUMANOID_ALIVE = 2.0  # Isaac Lab's alive_reward_scale
HUMANOID_OMEGA_SCALE, HUMANOID_QVEL_SCALE = 0.25, 0.1  # s_omega, s_q: Isaac Lab's observation scales (Table 1, e_v)


def humanoid_task(cpu_preset, paper_preset) -> Task:
    """Walk to a target on the floor and stand there (assets/humanoid.xml: 21 actuated joints, Isaac Lab's gears).
    qpos = [torso position (3), torso quaternion (4), 21 joints], qvel = [world linear velocity, body angular
    velocity, 21 joint speeds]; goal = target xy (2). Start: standing still at the origin facing +x, joints at 0;
    target 0.75-1.5 m away within +-60 deg of the facing direction. r0 (Table 1) is Isaac Lab's direct-humanoid
    reward without its velocity terms, a distance term, a target bonus and the braking-gated e_stand; a fall (torso
    below 0.8 m) terminates and pays -2 / (1 - gamma). The 57-D observation leaves out Isaac Lab's previous actions
    (the actor stays memoryless, Assumption 1). Every term and choice: docs/tasks.md, Humanoid."""
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, "humanoid.xml"))
    joint_lo, joint_hi = model.jnt_range[1:, 0].copy(), model.jnt_range[1:, 1].copy()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("right_foot", "left_foot")]
    foot_bottom = min(data.geom_xpos[g][2] - model.geom_size[g][2] for g in feet)  # boxes level at q = 0
    stand_height = float(data.qpos[2] - foot_bottom)  # calibrated standing torso height (1.253 m)

    def features(s: PhysState):
        """Torso rotation, horizontal facing unit vector, vector and distance to the target, heading_proj (cosine
        of the angle between facing and target direction) and joint positions scaled to [-1, 1] over their ranges."""
        xp, rot = namespace(s.qpos), quat_to_matrix(s.qpos[:, 3:7])
        forward = rot[:, :2, 0]  # torso x axis, horizontal part
        forward = forward / xp.clip(xp.linalg.vector_norm(forward, axis=1, keepdims=True), 1e-9, None)
        to_target = s.goal - s.qpos[:, :2]
        d_xy = xp.linalg.vector_norm(to_target, axis=1)
        heading_proj = xp.sum(forward * to_target, axis=1) / xp.clip(d_xy, 1e-9, None)
        lo, hi = constant_like(s.qpos, joint_lo), constant_like(s.qpos, joint_hi)
        joint_scaled = 2.0 * (s.qpos[:, 7:] - lo) / (hi - lo) - 1.0
        return rot, forward, to_target, d_xy, heading_proj, joint_scaled

    def braking_gate(d_xy):
        # paper: b(d) = 1[d <= 0.55] clip((0.55 - d) / 0.20, 0, 1)
        xp = namespace(d_xy)
        return xp.astype(d_xy <= 0.55, d_xy.dtype) * xp.clip((0.55 - d_xy) / 0.20, 0.0, 1.0)

    def stand_error(s: PhysState, rot):
        # paper: e_stand, a zeroth-order pseudo-Huber combination of root orientation, calibrated root height,
        # joint-mean error and joint-max error
        xp = namespace(rot)
        joints = xp.abs(s.qpos[:, 7:])
        x = xp.stack(
            [
                xp.acos(xp.clip(rot[:, 2, 2], -1.0, 1.0)) / 0.3,
                (s.qpos[:, 2] - stand_height) / 0.15,
                xp.mean(joints, axis=1) / 0.3,
                xp.max(joints, axis=1) / 0.8,
            ],
            axis=1,
        )
        return xp.mean(pseudo_huber(xp.clip(x, -3.0, 3.0)), axis=1)

    def observation(s: PhysState, f, with_velocity: bool):
        xp, (rot, forward, to_target, d_xy, heading_proj, joint_scaled) = namespace(s.qpos), f
        target_heading_frame = xp.stack(
            [
                forward[:, 0] * to_target[:, 0] + forward[:, 1] * to_target[:, 1],
                forward[:, 0] * to_target[:, 1] - forward[:, 1] * to_target[:, 0],
            ],
            1,
        )
        parts = [s.qpos[:, 2:3]]
        if with_velocity:
            v_body = einsum("nji,nj->ni", rot, s.qvel[:, :3])
            parts += [v_body, HUMANOID_OMEGA_SCALE * s.qvel[:, 3:6]]
        parts += [-rot[:, 2, :], target_heading_frame, d_xy[:, None], rot[:, 2:3, 2], heading_proj[:, None]]
        parts.append(joint_scaled)
        if with_velocity:
            parts.append(HUMANOID_QVEL_SCALE * s.qvel[:, 6:])
        return xp.concat(parts, axis=1)

    def reward(s: PhysState, f):
        # Table 1: r0 = r_default,ZO - alpha(d) tanh(d / s_p) + 2 sigma((0.35 - d) / 0.04) - 3 b(d) e_stand;
        # e_v = ||v_root||^2 + ||s_omega omega_root||^2 + sum ||s_q qdot||^2
        xp, (rot, _, _, d_xy, heading_proj, joint_scaled) = namespace(s.qpos), f
        up_proj, dtype = rot[:, 2, 2], s.qpos.dtype
        ctrl = s.ctrl if s.ctrl is not None else zeros_like(s.qpos, (s.qpos.shape[0], len(joint_lo)))
        gate = braking_gate(d_xy)
        heading = 0.5 * xp.clip(heading_proj / 0.8, None, 1.0)
        r_default_zo = (
            HUMANOID_ALIVE
            + 0.1 * xp.astype(up_proj > 0.93, dtype)
            + (1.0 - gate) * heading
            - 0.01 * xp.sum(xp.square(ctrl), axis=1)
            - xp.sum(xp.astype(joint_scaled > 0.98, dtype), axis=1)
        )
        r0 = (
            r_default_zo
            - (2.0 - gate) * xp.tanh(d_xy / 1.0)
            + 2.0 * logistic((0.35 - d_xy) / 0.04)
            - 3.0 * gate * stand_error(s, rot)
        )
        e_v = (
            xp.sum(xp.square(s.qvel[:, :3]), axis=1)
            + xp.sum(xp.square(HUMANOID_OMEGA_SCALE * s.qvel[:, 3:6]), axis=1)
            + xp.sum(xp.square(HUMANOID_QVEL_SCALE * s.qvel[:, 6:]), axis=1)
        )
        return r0, e_v

    def conditions(s: PhysState, f):
        # Table 4: d_xy < 0.35 m, ||v_root|| < 0.35 m/s, ||omega_root|| < 0.75 rad/s
        norm, d_xy = namespace(s.qpos).linalg.vector_norm, f[3]
        return {
            "position": d_xy < 0.35,
            "speed": norm(s.qvel[:, :3], axis=1) < 0.35,
            "spin": norm(s.qvel[:, 3:6], axis=1) < 0.75,
        }

    def fallen(s: PhysState):
        return s.qpos[:, 2] < HUMANOID_FALL_HEIGHT

    def sample_initial(rng, n: int):
        distance, bearing = rng.uniform(0.75, 1.5, n), rng.uniform(-math.pi / 3, math.pi / 3, n)
        xp, qpos = namespace(distance), zeros_like(distance, (n, model.nq))
        qpos[:, 2], qpos[:, 3] = stand_height, 1.0
        goal = xp.stack([distance * xp.cos(bearing), distance * xp.sin(bearing)], axis=1)
        return qpos, zeros_like(distance, (n, model.nv)), goal

    return Task(
        name="humanoid",
        xml="humanoid.xml",
        control_hz=60.0,
        eval_bank_size=640,
        goal_dim=2,
        features=features,
        observation=observation,
        reward=reward,
        conditions=conditions,
        sample_initial=sample_initial,
        terminated=fallen,
        cpu_preset=cpu_preset,
        fall_reward_rate=-HUMANOID_ALIVE,
        paper_preset=paper_preset,
    )


# The task table, laid out as Tables 1 / 4 (one row per task); each row's presets are PRESETS' (above Args' use).
TASKS: Dict[str, Task] = {
    t.name: t
    for t in [  # name, MJCF, links, cart, r0 offset (Table 1), CPU-preset overrides
        planar_task("acrobot", "acrobot.xml", 2, False, 1.0, TASK_PRESETS["acrobot"][0]),
        planar_task("pendubot", "pendubot.xml", 2, False, 1.0, TASK_PRESETS["pendubot"][0]),
        planar_task("cartpole", "cartpole.xml", 1, True, 1.0, TASK_PRESETS["cartpole"][0]),
        planar_task("double_cartpole", "double_cartpole.xml", 2, True, 2.0, TASK_PRESETS["double_cartpole"][0]),
        quadcopter_task(TASK_PRESETS["quadcopter"][0]),
        franka_task("full", TASK_PRESETS["franka"][0]),
        humanoid_task(*TASK_PRESETS["humanoid"]),
    ]
}
# --franka-target: the two reward variants of Franka Reach (Fig. 6), same targets and observation
FRANKA_TARGETS = {"full": TASKS["franka"], "partial": franka_task("partial", TASKS["franka"].cpu_preset)}
assert tuple(TASKS) == get_args(TaskName) and tuple(FRANKA_TARGETS) == get_args(FrankaTarget)


def task_of(cfg: dict) -> Task:
    """The task row of a resolved config (Franka's row depends on --franka-target; --speed-limit and
    --cart-damping change a planar row's physics)."""
    task = FRANKA_TARGETS[cfg["franka_target"]] if cfg["task"] == "franka" else TASKS[cfg["task"]]
    if cfg.get("speed_limit") is not None:
        limit = task.speed_limit.copy()
        limit[list(task.hinge_dofs)] = cfg["speed_limit"]
        task = dataclasses.replace(task, speed_limit=limit)
    if cfg.get("cart_damping") is not None:
        task = dataclasses.replace(task, cart_damping=cfg["cart_damping"])
    return task


# ----------------------------------------------------------------------------------------------------------------
# Batched environment: N MuJoCo copies stepped by mujoco.rollout C threads, gymnasium VectorEnv API
# (SAME_STEP autoreset, what PPO here uses: a finished env is reset inside step(), its last observation is in
# info["final_obs"]; NEXT_STEP, for gymnasium's stateful vector wrappers: the step after the last one resets it).


class StabilizeVecEnv(gym.vector.VectorEnv):
    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}  # the default; an instance may choose another
    torch_arrays = False  # numpy in and out (the warp backend takes and returns torch tensors)

    def __init__(
        self,
        task: Task,
        num_envs: int,
        obs_mode: str = "full",
        beta: float = 0.0,
        velocity_cap: Optional[float] = None,
        seed: int = 0,
        sim_threads: Optional[int] = None,
        gamma: float = 0.99,
        autoreset_mode: gym.vector.AutoresetMode = gym.vector.AutoresetMode.SAME_STEP,
    ):
        if autoreset_mode not in (gym.vector.AutoresetMode.SAME_STEP, gym.vector.AutoresetMode.NEXT_STEP):
            raise ValueError(f"autoreset_mode {autoreset_mode}: SAME_STEP or NEXT_STEP")
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self._next_step_reset = np.zeros(num_envs, dtype=bool)  # NEXT_STEP: envs whose episode ended last step
        self.task, self.num_envs, self.beta, self.velocity_cap = task, num_envs, beta, velocity_cap
        self.gamma, self.with_velocity = gamma, obs_mode == "full"
        self.model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, task.xml))
        m = self.model
        if task.cart_dof is not None:
            m.dof_damping[task.cart_dof] = task.cart_damping  # implicit in MuJoCo's Euler step, like a PhysX drive
        self.substeps = max(1, round(1.0 / (task.control_hz * m.opt.timestep)))
        self.dt = self.substeps * m.opt.timestep  # control period
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(m, self.spec)
        assert self.nstate == 1 + m.nq + m.nv + m.na, "state layout assumed [time, qpos, qvel, act]"
        self._physics = PhysicsThreads(m, num_envs, sim_threads or os.cpu_count() or 1)
        self.state = np.zeros((num_envs, self.nstate))
        self.goal = np.zeros((num_envs, task.goal_dim))
        self.sensor = np.zeros((num_envs, m.nsensordata))
        self.episode_step = np.zeros(num_envs, dtype=np.int64)
        self.diverged_total = 0
        self.physics_s, self.physics_calls = 0.0, 0  # wall time inside the MuJoCo call (benchmarks/throughput.py)
        self._ctrl = np.zeros((num_envs, self.substeps, m.nu))
        self._ctrl_lo, self._ctrl_hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        self.applied_ctrl = np.zeros((num_envs, m.nu))  # the clipped control of the last step (action costs)
        self._out = np.zeros((num_envs, self.substeps, self.nstate))
        self._sens_out = np.zeros((num_envs, self.substeps, m.nsensordata))
        self.rng = np.random.default_rng(seed)
        obs_dim = self.observe().shape[1]
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (m.nu,), np.float32)  # MJCF ctrlrange clamps
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)

    # --- state views ---
    def physics_state(self, idx: Optional[np.ndarray] = None) -> PhysState:
        """Every env's current physics state (views of the env's arrays), or the envs idx's (copies), as the task
        formulas take it."""
        nq, nv = self.model.nq, self.model.nv
        s = PhysState(
            self.state[:, 1 : 1 + nq], self.state[:, 1 + nq : 1 + nq + nv], self.sensor, self.goal, self.applied_ctrl
        )
        return s if idx is None else PhysState(*(x[idx] for x in s))

    def observe(self, idx: Optional[np.ndarray] = None) -> np.ndarray:
        """The policy observation of every env's current state (what reset/step returned last, after autoreset), or
        of the envs idx."""
        return self.task.observe(self.physics_state(idx), self.with_velocity).astype(np.float32)

    def _set_states(self, idx: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, goal: np.ndarray):
        nq, nv = self.model.nq, self.model.nv
        self.state[idx] = 0.0  # time 0, act 0
        self.state[idx, 1 : 1 + nq] = qpos
        self.state[idx, 1 + nq : 1 + nq + nv] = qvel
        self.goal[idx] = goal
        self.episode_step[idx] = 0
        if self.model.nsensordata:  # sensors of reset states (only on resets: a Python loop over reset envs)
            data = self._physics.datas[0]
            for i in np.atleast_1d(idx):
                mujoco.mj_setState(self.model, data, self.state[i], self.spec)
                mujoco.mj_forward(self.model, data)
                self.sensor[i] = data.sensordata

    def _reset_envs(self, idx: np.ndarray):
        qpos, qvel, goal = self.task.sample_initial(self.rng, len(idx))
        self._set_states(idx, qpos, qvel, goal)

    # --- gymnasium VectorEnv API ---
    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self._reset_envs(np.arange(self.num_envs))
        self._next_step_reset[:] = False
        return self.observe(), {}

    def reset_to(self, qpos: np.ndarray, qvel: np.ndarray, goal: np.ndarray):
        """Reset every env to given initial states (the selection bank)."""
        self._set_states(np.arange(self.num_envs), qpos, qvel, goal)
        return self.observe(), {}

    def randomize_episode_clock(self):
        """Spread episode time-outs over [0, episode_steps), as Isaac Lab's init_at_random_ep_len."""
        self.episode_step[:] = self.rng.integers(0, self.task.episode_steps, size=self.num_envs)

    def step(self, actions):
        task, m = self.task, self.model
        np.clip(
            np.asarray(actions, dtype=np.float64).reshape(self.num_envs, m.nu),
            self._ctrl_lo,
            self._ctrl_hi,
            out=self.applied_ctrl,
        )  # what MuJoCo applies (every actuator is ctrllimited)
        self._ctrl[:] = self.applied_ctrl[:, None, :]
        started = time.perf_counter()
        self._physics.step(self.state, self._ctrl, self.substeps, self._out, self._sens_out)
        self.physics_s += time.perf_counter() - started
        self.physics_calls += 1
        new_state, new_sensor = self._out[:, -1], self._sens_out[:, -1]
        # divergence: a MuJoCo warning stops that rollout (its time stops advancing) or the state is not finite.
        # The env keeps its last valid (pre-step) state, which gives this step's reward and final_obs, and is reset.
        diverged = ~np.isfinite(new_state).all(axis=1) | (
            new_state[:, 0] < self.state[:, 0] + self.dt - 0.5 * m.opt.timestep
        )
        if diverged.any():
            new_state[diverged], new_sensor[diverged] = self.state[diverged], self.sensor[diverged]
        self.state[:], self.sensor[:] = new_state, new_sensor
        if task.speed_limit is not None:
            qvel = self.state[:, 1 + m.nq : 1 + m.nq + m.nv]
            np.clip(qvel, -task.speed_limit, task.speed_limit, out=qvel)
        s = self.physics_state()
        features = task.features(s)  # once per step, for the observation, reward and success
        r0, e_v, success, parts = task.step_outcome(s, features)
        terminated = task.terminated(s) if task.terminated is not None else np.zeros(self.num_envs, dtype=bool)
        self.episode_step += 1
        truncated = (self.episode_step >= task.episode_steps) | diverged
        terminated &= ~diverged
        reward = task.shaped_reward(r0, e_v, terminated, self.beta, self.velocity_cap, self.gamma)
        if diverged.any():  # only a non-finite state given to step() can leave non-finite values here
            reward, r0, e_v = (np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0) for x in (reward, r0, e_v))
        obs = task.observation(s, features, self.with_velocity).astype(np.float32)
        done = terminated | truncated
        info = {"r0": r0, "e_v": e_v, "success": success, "diverged": diverged}
        if parts is not None:
            info["success_parts"] = parts
        if self.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP:
            return self._next_step_autoreset(obs, reward, terminated, truncated, info)
        if done.any():
            idx = np.flatnonzero(done)
            info["final_obs"], info["_final_obs"] = obs.copy(), done
            self._reset_envs(idx)
            self.diverged_total += int(diverged.sum())
            obs[idx] = self.observe(idx)
        return obs, reward.astype(np.float32), terminated, truncated, info

    def _next_step_autoreset(self, obs, reward, terminated, truncated, info):
        """NEXT_STEP: envs that ended at the previous step ignore this step's action and start a new episode (reset
        observation, reward 0, not done); envs that end now keep their last observation until the next step."""
        idx = np.flatnonzero(self._next_step_reset)
        if len(idx):
            self._reset_envs(idx)
            obs[idx] = self.observe(idx)
            reward, terminated, truncated = reward.copy(), terminated.copy(), truncated.copy()
            reward[idx], terminated[idx], truncated[idx] = 0.0, False, False
            for key in ("r0", "e_v", "success", "diverged"):
                info[key] = info[key].copy()
                info[key][idx] = 0
        self._next_step_reset = terminated | truncated
        self.diverged_total += int(info["diverged"].sum())
        return obs, reward.astype(np.float32), terminated, truncated, info

    def close(self, **kwargs):
        self._physics.close()

    # --- snapshots for exact resume ---
    def snapshot(self) -> dict:
        return dict(
            state=self.state.copy(),
            goal=self.goal.copy(),
            sensor=self.sensor.copy(),
            episode_step=self.episode_step.copy(),
            rng=self.rng.bit_generator.state,
            diverged_total=self.diverged_total,
        )

    def restore(self, snap: dict):
        self.state[:], self.goal[:], self.sensor[:] = snap["state"], snap["goal"], snap["sensor"]
        self.episode_step[:] = snap["episode_step"]
        self.rng.bit_generator.state = snap["rng"]
        self.diverged_total = snap["diverged_total"]


def start_bank(task: Task, size: int, seed: int = SELECTION_BANK_SEED):
    """A fixed bank of `size` initial states from the training distribution: the selection bank (every evaluation
    during training, best.pt) by default, the held-out test bank with seed=TEST_BANK_SEED."""
    return task.sample_initial(np.random.default_rng(seed), size)


def env_for(
    cfg: dict, num_envs: int, sim_threads: Optional[int] = None, seed: int = 0, device="cpu", sim=None, task=None
):
    """The environment of a resolved config (task, observation, reward, discount), with num_envs copies, on the
    config's physics backend (or `sim`): a StabilizeVecEnv, or a ppo_stabilize_warp.WarpVecEnv on `device`.
    task: the config's row (task_of(cfg)) unless given (play.py: the row with every condition reported)."""
    task, sim = task or task_of(cfg), sim or cfg.get("sim", "mujoco")
    common = dict(seed=seed, gamma=cfg["gamma"])
    if sim == "warp":
        import ppo_stabilize_warp

        compile_env = bool(cfg.get("compile_env") or cfg.get("compile"))  # --compile: the env's block too
        flags = dict(deterministic=bool(cfg.get("deterministic")), compile_env=compile_env)
        return ppo_stabilize_warp.WarpVecEnv(
            task, num_envs, cfg["obs"], cfg["beta"], cfg["velocity_cap"], device=device, **common, **flags
        )
    return StabilizeVecEnv(
        task, num_envs, cfg["obs"], cfg["beta"], cfg["velocity_cap"], sim_threads=sim_threads, **common
    )


def env_actions(env, action: torch.Tensor):
    """Actions as the env takes them: a numpy array (C backend) or the tensor on its device (warp backend)."""
    return action if env.torch_arrays else action.cpu().numpy()


# ----------------------------------------------------------------------------------------------------------------
# Agent: separate actor and critic MLPs, scalar state-independent std, empirical observation normalization
# (rsl_rl: Table 5; docs/rsl_rl_semantics.md sections 3-12).
ACTIVATIONS = {"elu": nn.ELU, "lrelu": nn.LeakyReLU, "relu": nn.ReLU, "tanh": nn.Tanh}
assert tuple(ACTIVATIONS) == get_args(Activation)


class EmpiricalNormalization(nn.Module):
    # rsl_rl EmpiricalNormalization: pooled running mean/var, output (x - mean) / (std + eps), eps = 0.01, no clip
    def __init__(self, dim: int, eps: float = 1e-2):
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros((), dtype=torch.long))
        self._count = 0  # count on the host: the update's rate needs no device-to-host copy

    def _load_from_state_dict(self, *args, **kwargs):
        super()._load_from_state_dict(*args, **kwargs)
        self._count = int(self.count)

    def forward(self, x):
        return (x - self.mean) / (self.var.sqrt() + self.eps)

    @torch.no_grad()
    def update(self, x):
        # in-place add_ (what += does on a tensor) without nn.Module.__setattr__'s bookkeeping on every step
        n_b = x.shape[0]
        self.count.add_(n_b)
        self._count += n_b
        rate = n_b / self._count
        batch_mean, batch_var = x.mean(0), x.var(0, unbiased=False)
        delta = batch_mean - self.mean
        self.mean.add_(rate * delta)
        self.var.add_(rate * (batch_var - self.var + delta * (batch_mean - self.mean)))


def mlp(in_dim: int, hidden: Tuple[int, ...], out_dim: int, activation: str) -> nn.Sequential:
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), ACTIVATIONS[activation]()]
        d = h
    layers.append(nn.Linear(d, out_dim))  # linear head, PyTorch default init (as rsl_rl)
    return nn.Sequential(*layers)


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden, activation: str, init_std: float):
        super().__init__()
        self.normalizer = EmpiricalNormalization(obs_dim)
        self.actor = mlp(obs_dim, hidden, act_dim, activation)
        self.critic = mlp(obs_dim, hidden, 1, activation)
        self.std = nn.Parameter(init_std * torch.ones(act_dim))  # "scalar" std type, learned

    def actor_parameters(self):
        return list(self.actor.parameters()) + [self.std]

    def action_std(self, mean):
        return self.std.clamp_min(1e-6).expand_as(mean)  # one row per action mean, as Normal(mean, std) holds it

    def policy_mean(self, obs):
        """The Gaussian policy's mean: the deterministic action of evaluation (eq. 7) and replays."""
        return self.actor(self.normalizer(obs))

    def value(self, obs):
        return self.critic(self.normalizer(obs)).squeeze(-1)

    def mean_and_value(self, obs):
        """The policy mean and the value from one normalization (rollout and update; std is action_std(mean))."""
        x = self.normalizer(obs)
        return self.actor(x), self.critic(x).squeeze(-1)


def agent_for(cfg: dict, obs_dim: int, act_dim: int) -> Agent:
    """A fresh agent with a resolved config's network shape and initial std."""
    return Agent(obs_dim, act_dim, tuple(cfg["hidden"]), cfg["activation"], cfg["init_std"])


def agent_from_checkpoint(ckpt: dict, cfg: dict) -> Agent:
    """A checkpoint's agent, on the CPU, in eval mode (replays, probes, diagnostics)."""
    agent = agent_for(cfg, ckpt["obs_dim"], ckpt["agent"]["std"].numel())
    agent.load_state_dict(ckpt["agent"])
    return agent.eval()


# ----------------------------------------------------------------------------------------------------------------
# PPO pieces (docs/rsl_rl_semantics.md sections 13-26; "rsl_rl §N" below is its section N)
# Diagonal-Gaussian formulas, per action dimension: torch.distributions.Normal's log_prob and entropy and its
# Normal-Normal KL, written out with the same operations in the same order (bit-identical values and gradients,
# tests/test_identical_metrics.py), without building and validating distribution objects on every rollout step.
LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def gaussian_log_prob(x, mean, std):
    return -((x - mean) ** 2) / (2 * std**2) - std.log() - LOG_SQRT_2PI


def gaussian_entropy(std):
    return 0.5 + 0.5 * math.log(2 * math.pi) + torch.log(std)


def gaussian_kl(mean_p, std_p, mean_q, std_q):
    """KL(p || q)."""
    var_ratio = (std_p / std_q).pow(2)
    t1 = ((mean_p - mean_q) / std_q).pow(2)
    return 0.5 * (var_ratio + t1 - 1 - var_ratio.log())


def compute_gae(rewards, values, dones, last_values, gamma: float, lam: float):
    """GAE over [T, N] tensors; `rewards` already contain the time-out bootstrap gamma * V(s_t) (rsl_rl §14).
    Returns (returns, advantages). dones cut the recursion for terminations and time-outs alike (rsl_rl §15)."""
    T = rewards.shape[0]
    advantages = torch.zeros_like(rewards)
    next_adv = torch.zeros_like(last_values)
    next_values = last_values
    for t in reversed(range(T)):
        not_done = 1.0 - dones[t]
        delta = rewards[t] + not_done * gamma * next_values - values[t]
        next_adv = delta + not_done * gamma * lam * next_adv
        advantages[t] = next_adv
        next_values = values[t]
    return advantages + values, advantages


def bootstrap_time_outs(rewards, values, time_outs, gamma: float):
    """rsl_rl time-out bootstrapping (rsl_rl §14): r_t += gamma * V(s_t) on time-out steps, V of the pre-step obs."""
    return rewards + gamma * values * time_outs


def adaptive_lr(lr: float, kl_mean: float, desired_kl: float) -> float:
    """rsl_rl's adaptive schedule (rsl_rl §25), applied every minibatch."""
    if kl_mean > 2.0 * desired_kl:
        return max(1e-5, lr / 1.5)
    if 0.0 < kl_mean < desired_kl / 2.0:
        return min(1e-2, lr * 1.5)
    return lr


def minibatch_losses(agent: Agent, mb: dict, eps: float, value_loss_coef: float, entropy_coef: float) -> dict:
    """PPO's losses of one minibatch (rsl_rl §19-24), as tensors: the loss to minimize and what is logged."""
    mean, values = agent.mean_and_value(mb["obs"])
    std = agent.action_std(mean)
    log_prob = gaussian_log_prob(mb["actions"], mean, std).sum(-1)
    entropy = gaussian_entropy(std).sum(-1)
    with torch.no_grad():  # KL(old || new), summed over action dims, mean over the minibatch (rsl_rl §24)
        kl = gaussian_kl(mb["mu"], mb["sigma"], mean, std).sum(-1).mean()
    adv = mb["advantages"]
    ratio = torch.exp(log_prob - mb["log_prob"])
    surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1 - eps, 1 + eps)).mean()  # rsl_rl §19
    old_values, returns = mb["values"], mb["returns"]
    v_clipped = old_values + (values - old_values).clamp(-eps, eps)
    value_loss = torch.max((values - returns).square(), (v_clipped - returns).square()).mean()  # rsl_rl §20
    entropy_mean = entropy.mean()
    loss = surrogate + value_loss_coef * value_loss - entropy_coef * entropy_mean
    with torch.no_grad():
        clip_fraction = ((ratio - 1).abs() > eps).float().mean()
    return dict(
        loss=loss,
        policy_loss=surrogate,
        value_loss=value_loss,
        entropy=entropy_mean,
        kl=kl,
        clip_fraction=clip_fraction,
    )


def ppo_update(agent: Agent, optimizer, batch: dict, cfg: dict, lr: float, generator, losses_of=minibatch_losses):
    """5 epochs x 4 minibatches over one randperm reused every epoch (rsl_rl §17). losses_of: minibatch_losses, or
    its torch.compile (--compile). Returns (lr, stats)."""
    n = batch["obs"].shape[0]
    mb_size = n // cfg["minibatches"]
    perm = torch.randperm(n, generator=generator).to(batch["obs"].device)
    # the same perm every epoch: gather each minibatch once (fresh tensors, as a per-epoch gather makes them)
    used = ("obs", "actions", "mu", "sigma", "advantages", "log_prob", "values", "returns")
    minibatches = [
        {key: batch[key][perm[k * mb_size : (k + 1) * mb_size]] for key in used} for k in range(cfg["minibatches"])
    ]
    stats = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "kl": 0.0, "clip_fraction": 0.0}
    n_updates = 0
    for _ in range(cfg["epochs"]):
        for mb in minibatches:
            losses = losses_of(agent, mb, cfg["clip_param"], cfg["value_loss_coef"], cfg["entropy_coef"])
            kl_mean = losses["kl"].item()
            if cfg["desired_kl"] is not None:  # the step below takes the learning rate of this minibatch's KL
                lr = adaptive_lr(lr, kl_mean, cfg["desired_kl"])
                for g in optimizer.param_groups:
                    g["lr"] = lr
            optimizer.zero_grad()
            losses["loss"].backward()
            nn.utils.clip_grad_norm_(agent.actor_parameters(), cfg["max_grad_norm"])  # rsl_rl §22 (v4/v5)
            nn.utils.clip_grad_norm_(agent.critic.parameters(), cfg["max_grad_norm"])
            optimizer.step()
            for key in stats:
                stats[key] += kl_mean if key == "kl" else losses[key].item()
            n_updates += 1
    return lr, {k: v / n_updates for k, v in stats.items()}


# ----------------------------------------------------------------------------------------------------------------
# Evaluation (eq. 7): deterministic policy mean, 600 steps on the fixed bank
def success_metrics(inside: np.ndarray, dt: float) -> dict:
    """eq. 7 from C_{i,t} of shape [T, N]: Success Rate = fraction of trajectories that ever enter the set;
    Dwell = dt * mean over trajectories of the longest contiguous run inside; occupancy = fraction of steps inside."""
    inside = np.asarray(inside, dtype=bool)
    T, N = inside.shape
    run = np.zeros(N, dtype=np.int64)
    longest = np.zeros(N, dtype=np.int64)
    for t in range(T):  # vectorized over trajectories
        run = np.where(inside[t], run + 1, 0)
        np.maximum(longest, run, out=longest)
    return {
        "success_rate": float(inside.any(axis=0).mean()),
        "dwell": float(dt * longest.mean()),
        "occupancy": float(inside.mean()),
    }


@torch.no_grad()
def evaluate(policy, env: StabilizeVecEnv, bank, device, action_clip: Optional[float]) -> dict:
    """eq. 7 of a deterministic policy on a bank of starts: success rate, dwell, occupancy (and the means of r0 and
    e_v, Fig. 6's parts of C). policy: an Agent (its policy mean) or any callable from an observation tensor
    [N, obs_dim] to actions [N, act_dim] (stabilize_envs.score_policy wraps numpy policies)."""
    policy = getattr(policy, "policy_mean", policy)
    obs, _ = env.reset_to(*bank)
    outputs = []  # per step: the env's outputs that eq. 7 and the means need, in its array type
    with torch_threads_for(env.num_envs):  # a policy step on the bank's rows
        for _ in range(env.task.episode_steps):
            action = policy(torch.as_tensor(obs, device=device))
            if action_clip is not None:
                action = action.clamp(-action_clip, action_clip)
            obs, _, terminated, _, info = env.step(env_actions(env, action))
            parts = list(info.get("success_parts", {}).values())
            outputs.append((info["success"], info["diverged"], terminated, info["r0"], info["e_v"], *parts))
    stack = torch.stack if env.torch_arrays else np.stack
    success, diverged_at, terminated_at, r0_at, e_v_at, *parts_at = (to_numpy(stack(list(x))) for x in zip(*outputs))
    part_names = list(info.get("success_parts", {}))
    inside, r0_sum, ev_sum, running_steps, part_sums = [], 0.0, 0.0, 0, {}
    # a diverged or terminated (fallen) trajectory is outside the set from then on; the env's autoreset restarts it,
    # which must not count
    diverged, fell = np.zeros(env.num_envs, dtype=bool), np.zeros(env.num_envs, dtype=bool)
    for t in range(env.task.episode_steps):
        out_before = diverged | fell  # this step's C still counts for a trajectory that ends with it
        diverged |= diverged_at[t]
        fell |= terminated_at[t]
        counted = ~out_before & ~diverged_at[t]
        inside.append(success[t] & counted)
        for name, part in zip(part_names, parts_at):  # Fig. 6: occupancies of parts of C
            part_sums[name] = part_sums.get(name, 0.0) + float((part[t] & counted).mean())
        running = ~out_before  # mean r0 and e_v over the trajectories still in their first episode
        if running.any():
            r0_sum += r0_at[t][running].mean()
            ev_sum += e_v_at[t][running].mean()
            running_steps += 1
    metrics = success_metrics(np.stack(inside), env.dt)
    metrics.update(
        mean_r0=float(r0_sum / max(running_steps, 1)),
        mean_e_v=float(ev_sum / max(running_steps, 1)),
        diverged=int(diverged.sum()),
        **{name: total / env.task.episode_steps for name, total in part_sums.items()},
    )
    if env.task.terminated is not None:
        metrics["fell"] = int(fell.sum())  # trajectories of the bank that fell (terminated) within the episode
    return metrics


# ----------------------------------------------------------------------------------------------------------------
# Configuration and run folder
@dataclass(frozen=True)
class Runtime:
    """Where and how a run runs, not what it is: the Args fields that are no part of its Config or run name."""

    device: str = "cpu"
    run_name: Optional[str] = None
    runs_dir: str = "runs"
    resume: Optional[str] = None  # a run folder or checkpoint, as its real path
    progress: bool = True
    capture_video: bool = False
    sim_threads: Optional[int] = None
    torch_threads: Optional[int] = None

    @classmethod
    def of(cls, args: "Args") -> "Runtime":
        """The runtime flags of the command line, each folder as its real path (one form, whatever form was given)."""
        flags = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
        return cls(**dict(flags, runs_dir=real_path(args.runs_dir), resume=real_path(args.resume)))


RUNTIME_FIELDS = tuple(f.name for f in dataclasses.fields(Runtime))


@dataclass(frozen=True, eq=False)
class Config(Mapping):
    """What a run is: resolved once from Args and the presets (resolve_config), saved as config.json, hashed into
    the run name, and loaded back from a checkpoint by --resume (resumed_config). Read as a mapping, cfg["beta"], in
    its JSON form: the settings of OPTIONAL are absent unless set (and sim unless 'warp'), so that a setting added to
    the experiment never changes the config, or the name, of the runs made before it."""

    task: str
    beta: float
    velocity_cap: Optional[float]
    obs: str
    preset: str
    seed: int
    num_envs: int
    num_steps: int
    iterations: int
    checkpoint_interval: int
    hidden: Tuple[int, ...]
    activation: str
    eval_bank_size: int
    learning_rate: float
    desired_kl: float
    init_std: float
    entropy_coef: float
    action_clip: Optional[float]
    gamma: float
    gae_lambda: float
    clip_param: float
    epochs: int
    minibatches: int
    value_loss_coef: float
    max_grad_norm: float
    franka_target: Optional[str] = None  # franka only
    speed_limit: Optional[float] = None
    cart_damping: Optional[float] = None
    stop_success: Optional[float] = None  # cpu-long's stopping rule
    stop_dwell: Optional[float] = None
    deterministic: Optional[bool] = None  # warp only
    compile_env: Optional[bool] = None
    compile: Optional[bool] = None
    sim: str = "mujoco"

    OPTIONAL = "franka_target speed_limit cart_damping stop_success stop_dwell deterministic compile_env compile"

    def __post_init__(self):
        form = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        form = {k: v for k, v in form.items() if not (k in self.OPTIONAL.split() and v is None)}
        if form["sim"] == "mujoco":
            del form["sim"]
        object.__setattr__(self, "_json", dict(form, hidden=list(self.hidden)))

    @classmethod
    def from_json(cls, form: Mapping) -> "Config":
        """The Config of a JSON form (config.json, a checkpoint's config); ConfigError naming a key it does not have."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(form) - names)
        if unknown:
            raise ConfigError(f"a run config with settings this ppo_stabilize.py does not have: {', '.join(unknown)}")
        return cls(**{k: tuple(v) if k == "hidden" else v for k, v in form.items()})

    def to_json(self) -> dict:
        return dict(self._json)

    def __getitem__(self, key: str):
        return self._json[key]

    def __iter__(self):
        return iter(self._json)

    def __len__(self) -> int:
        return len(self._json)


def resumed_config(args: Args) -> Config:
    """--resume: the run's own Config, from its checkpoint's config. --iterations (where given) and --sim (always,
    the backend of this stretch) may change; any other setting given with another value than the run's is refused
    in one line (setting: recorded -> given). A path that is no checkpoint is refused by load_checkpoint later."""
    path = latest_checkpoint(args.resume) or args.resume if os.path.isdir(args.resume) else args.resume
    try:
        saved = torch.load(path, map_location="cpu", weights_only=False)["config"]
    except Exception:  # not a checkpoint: prepare_run's load_checkpoint gives the one-line reason
        return resolve_config(args)
    recorded = Config.from_json(saved)
    defaults = {f.name: f.default for f in dataclasses.fields(Args) if f.name not in RUNTIME_FIELDS}
    as_json = lambda v: json.loads(json.dumps(v))  # noqa: E731 (tuples and lists compare alike)
    conflicts = [
        f"{name}: {getattr(recorded, name)!r} -> {getattr(args, name)!r}"
        for name, default in defaults.items()
        if name not in ("iterations", "sim")
        and getattr(args, name) != default
        and as_json(getattr(args, name)) != as_json(getattr(recorded, name))
    ]
    if conflicts:
        raise ConfigError(
            f"--resume {args.resume}: the run was made with other settings ({'; '.join(conflicts)}); give only "
            "--iterations or --sim, or none"
        )
    iterations = recorded.iterations if args.iterations is None else args.iterations
    cfg = dataclasses.replace(recorded, iterations=iterations, sim=args.sim)
    check_config(cfg.to_json(), TASKS[cfg.task].fall_reward_rate)
    return cfg


def resolve_config(args: Args) -> Config:
    """The run's config: the arguments, every None filled from the preset (Tables 5-6 or the CPU preset). What is
    refused, as a one-line ConfigError, is stabilize_utils.config_checks'."""
    choices = dict(task=TASKS, obs=OBS_MODES, preset=PRESETS, activation=ACTIVATIONS, franka_target=FRANKA_TARGETS)
    settings = dataclasses.asdict(args)
    check_arguments(settings, choices, TASKS)
    task = TASKS[args.task]
    preset = {**PAPER_PRESET, **task.paper_preset} if args.preset == "paper" else {**CPU_PRESET, **task.cpu_preset}
    if args.preset == "cpu-long":
        preset.update(LONG_STOP, iterations=None)  # iterations: LONG_BUDGET_STEPS over the resolved batch, below
    values = {k: v for k, v in settings.items() if k not in RUNTIME_FIELDS}
    values["franka_target"] = (args.franka_target or "full") if args.task == "franka" else None
    for key, value in preset.items():
        if values[key] is None:
            values[key] = value
    if values["iterations"] is None:  # cpu-long: the budget in env steps over the resolved batch (< 1 is refused)
        values["iterations"] = math.ceil(LONG_BUDGET_STEPS / max(1, values["num_envs"] * values["num_steps"]))
    if values["eval_bank_size"] is None:
        values["eval_bank_size"] = task.eval_bank_size
    cfg = Config.from_json(values)
    check_config(cfg.to_json(), task.fall_reward_rate)
    return cfg


def default_run_name(cfg: Mapping) -> str:
    """<task>__beta<β>__cap<c>__<obs>__<preset>__s<seed>__<8 hex digits of the SHA-1 of the config's JSON form>."""
    digest = hashlib.sha1(json.dumps(dict(cfg), sort_keys=True).encode()).hexdigest()[:8]
    cap = "none" if cfg["velocity_cap"] is None else f"{cfg['velocity_cap']:g}"
    task = cfg["task"] + (f"_{cfg['franka_target']}" if "franka_target" in cfg else "")
    task += f"_vmax{cfg['speed_limit']:g}" if "speed_limit" in cfg else ""
    task += f"_damp{cfg['cart_damping']:g}" if "cart_damping" in cfg else ""
    task += f"_{cfg['sim']}" if "sim" in cfg else ""
    return f"{task}__beta{cfg['beta']:g}__cap{cap}__{cfg['obs']}__{cfg['preset']}__s{cfg['seed']}__{digest}"


def load_checkpoint(path: str, cfg: dict, flag: str = "--resume") -> dict:
    """A checkpoint of this experiment (stabilize_utils.checkpoints.load_checkpoint): ConfigError, its message
    starting with `flag` and the path, unless task, observation and config match (--iterations and --sim aside)."""
    return checkpoints.load_checkpoint(path, cfg, observation_dim(cfg), flag)


def zero_state(task: Task) -> PhysState:
    """One all-zero physics state of a task's model: for what depends only on shapes (observation size, the names
    of Table 4's conditions)."""
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, task.xml))
    return PhysState(*(np.zeros((1, n)) for n in (model.nq, model.nv, model.nsensordata, task.goal_dim)))


def observation_dim(cfg: dict) -> int:
    task = task_of(cfg)
    return task.observe(zero_state(task), cfg["obs"] == "full").shape[1]


def prepare_run(run: Runtime, cfg: dict):
    """The run folder and whether to resume, decided before anything is written (stabilize_utils.run_folder):
    (run_dir, checkpoint or None, finished summary or None)."""
    name = run.run_name or default_run_name(cfg)
    return prepare_run_folder(run.resume, run.runs_dir, name, cfg, lambda path: load_checkpoint(path, cfg))


# ----------------------------------------------------------------------------------------------------------------
# Training
METRIC_FIELDS = (  # metrics.csv's columns
    "iteration env_steps wall_s sps mean_return mean_episode_r0 mean_r0 mean_e_v "
    "policy_loss value_loss entropy kl clip_fraction learning_rate action_std diverged_total"
).split()


# TensorBoard (docs/ppo_stabilize.md, Logged metrics): the tag of each value logged per iteration (metrics.csv's
# columns and the physics time), and of each evaluation field (eq. 7 on the selection bank)
EPISODE_MEANS = ("mean_return", "mean_episode_r0", "mean_r0", "mean_e_v")  # NaN when no episode ended: not logged
ITERATION_TAGS = {
    **{k: f"train/{k}" for k in EPISODE_MEANS},
    **{k: f"loss/{k}" for k in ("policy_loss", "value_loss", "entropy", "kl", "clip_fraction")},
    **{k: f"train/{k}" for k in ("learning_rate", "action_std")},
    **{k: f"perf/{k}" for k in ("sps", "physics_ms_per_step", "diverged_total")},  # physics: inside the MuJoCo calls
}
EVALUATION_TAGS = {k: f"eval/{k}" for k in ("success_rate", "dwell", "occupancy", "mean_r0", "mean_e_v")}


def tagged(values: dict, tags: Dict[str, str]) -> dict:
    """{tag: value} of the values `tags` names, but an EPISODE_MEANS value that is NaN (no episode ended)."""
    return {tag: values[k] for k, tag in tags.items() if k not in EPISODE_MEANS or math.isfinite(values[k])}


def rollout_storage(T: int, N: int, obs_dim: int, act_dim: int, device) -> Dict[str, torch.Tensor]:
    buf = {
        k: torch.zeros((T, N, d), device=device)
        for k, d in (("obs", obs_dim), ("actions", act_dim), ("mu", act_dim), ("sigma", act_dim))
    }
    buf.update({k: torch.zeros((T, N), device=device) for k in ("rewards", "dones", "values", "log_prob")})
    return buf


def collect_rollout(
    agent: Agent, env, obs_t: torch.Tensor, buf: dict, episode_sums: np.ndarray, cfg: dict, device, policy=None
):
    """One PPO rollout: num_steps stochastic steps of every env into buf (the normalizer is updated on post-step
    observations), then GAE returns and whole-batch normalized advantages. episode_sums (2, N) holds each env's
    running return and r0 sum and is updated in place. Returns (next obs, flat batch for ppo_update, rollout stats
    with the unnormalized advantages and episode boundaries, for logging and for probe_critic.py). policy:
    agent.mean_and_value (None), or its torch.compile (--compile)."""
    T, N = buf["rewards"].shape
    policy = policy or agent.mean_and_value
    clip, outputs = cfg["action_clip"], []  # the env's per-step outputs, in its array type until the rollout ends
    with torch.inference_mode(), torch_threads_for(N):
        sigma = agent.action_std(buf["mu"][0])  # state-independent: one std for the whole rollout
        for t in range(T):
            mean, value = policy(obs_t)
            action = torch.normal(mean, sigma)  # = Normal(mean, sigma).sample(), the same draws
            buf["obs"][t], buf["actions"][t], buf["mu"][t], buf["values"][t] = obs_t, action, mean, value
            env_action = action if clip is None else action.clamp(-clip, clip)
            next_obs, reward, terminated, truncated, info = env.step(env_actions(env, env_action))
            obs_t = torch.as_tensor(next_obs, device=device)
            agent.normalizer.update(obs_t)  # post-step observation, rollout only (rsl_rl §12)
            outputs.append((reward, terminated, truncated, info["r0"], info["e_v"]))
        last_values = agent.value(obs_t)
    # one stack and (warp) one device-to-host copy per output, then the episode bookkeeping step by step
    stack = torch.stack if env.torch_arrays else np.stack
    rewards, terminated_all, truncated_all, r0_all, e_v_all = (to_numpy(stack(list(x))) for x in zip(*outputs))
    episode_return, episode_r0 = episode_sums  # views
    r0_sum, ev_sum, finished_returns, finished_r0 = 0.0, 0.0, [], []
    for t in range(T):
        episode_return += rewards[t]
        episode_r0 += r0_all[t]
        r0_sum += r0_all[t].mean()
        ev_sum += e_v_all[t].mean()
        done = terminated_all[t] | truncated_all[t]
        if done.any():
            finished_returns.extend(episode_return[done].tolist())
            finished_r0.extend(episode_r0[done].tolist())
            episode_return[done] = 0.0
            episode_r0[done] = 0.0
    with torch.inference_mode(), torch_threads_for(N):
        # whole-rollout tensors, elementwise the same operations as step by step
        buf["sigma"][:] = sigma
        buf["log_prob"][:] = gaussian_log_prob(buf["actions"], buf["mu"], sigma).sum(-1)
        time_outs = torch.from_numpy(truncated_all).to(device, torch.float32)
        buf["rewards"][:] = bootstrap_time_outs(
            torch.from_numpy(rewards).to(device), buf["values"], time_outs, cfg["gamma"]
        )
        buf["dones"][:] = torch.from_numpy(terminated_all | truncated_all).to(device, torch.float32)
    returns, advantages = compute_gae(
        buf["rewards"], buf["values"], buf["dones"], last_values, cfg["gamma"], cfg["gae_lambda"]
    )
    normalized = (advantages - advantages.mean()) / (advantages.std() + 1e-8)  # whole batch (rsl_rl §16)
    batch = {k: v.reshape(T * N, *v.shape[2:]) for k, v in buf.items()}
    batch["returns"], batch["advantages"] = returns.reshape(-1), normalized.reshape(-1)
    stats = dict(r0_sum=r0_sum, e_v_sum=ev_sum, finished_returns=finished_returns, finished_r0=finished_r0)
    stats.update(returns=returns, advantages=advantages, dones=buf["dones"].clone(), last_values=last_values)
    return obs_t, batch, stats


def has_stopping_rule(cfg: dict) -> bool:
    """Does the run stop early (--stop-success / --stop-dwell, set by cpu-long)? The keys are in a config only then,
    so that the configs and run names of the other runs stay as they were."""
    return "stop_success" in cfg


def stop_rule_met(cfg: dict, evaluations: List[dict]) -> bool:
    """The stopping rule of --stop-success / --stop-dwell (cpu-long): the median success rate and the median dwell of
    the last STOP_WINDOW evaluations reach both (a single evaluation, noisy, would report its own threshold)."""
    if not has_stopping_rule(cfg) or len(evaluations) < STOP_WINDOW:
        return False
    median = median_of_last(evaluations, STOP_WINDOW)
    return median["success_rate"] >= cfg["stop_success"] and median["dwell"] >= cfg["stop_dwell"]


def test_bank_evaluation(
    cfg: dict, run_dir: str, final_iteration: int, sim_threads=None, device="cpu", headline_iteration=None
) -> dict:
    """best_test, final_test and paper_cadence_best_test: best.pt (selected on the selection bank), the final
    checkpoint and the headline's (the paper-cadence best, selected on the selection bank), each evaluated on the
    held-out test bank (eq. 7: success rate, dwell, occupancy). Nothing is ever selected on this bank."""
    ckpt_dir = os.path.join(run_dir, "checkpoints")
    paths = dict(
        best_test=os.path.join(ckpt_dir, "best.pt"), final_test=os.path.join(ckpt_dir, f"model_{final_iteration}.pt")
    )
    if headline_iteration is not None:
        paths["paper_cadence_best_test"] = os.path.join(ckpt_dir, f"model_{headline_iteration}.pt")
    bank = start_bank(task_of(cfg), cfg["eval_bank_size"], TEST_BANK_SEED)
    env = env_for(cfg, cfg["eval_bank_size"], sim_threads, device=device)
    out, done = {}, {}
    try:
        for key, path in paths.items():
            if not os.path.exists(path):
                out[key] = None
                continue
            ckpt = torch.load(path, map_location="cpu", weights_only=False)
            if ckpt["iteration"] not in done:
                agent = agent_from_checkpoint(ckpt, cfg).to(device).eval()
                metrics = evaluate(agent, env, bank, torch.device(device), cfg["action_clip"])
                done[ckpt["iteration"]] = dict(
                    iteration=ckpt["iteration"], **{k: metrics[k] for k in ("success_rate", "dwell", "occupancy")}
                )
            out[key] = done[ckpt["iteration"]]
    finally:
        env.close()
    return out


def iteration_row(loop: LoopState, rollout: dict, losses: dict, agent, env, wall_s: float, sps: float) -> dict:
    """metrics.csv's row of the iteration just finished; mean_return is eq. appendix_mean_return over the episodes
    that finished in it (NaN when none did)."""
    finished, finished_r0, T = rollout["finished_returns"], rollout["finished_r0"], len(rollout["returns"])
    return dict(
        iteration=loop.iteration,
        env_steps=loop.env_steps,
        wall_s=round(wall_s, 2),
        sps=round(sps),
        mean_return=float(np.mean(finished)) if finished else float("nan"),
        mean_episode_r0=float(np.mean(finished_r0)) if finished_r0 else float("nan"),
        mean_r0=rollout["r0_sum"] / T,
        mean_e_v=rollout["e_v_sum"] / T,
        learning_rate=loop.learning_rate,
        action_std=agent.std.mean().item(),
        diverged_total=env.diverged_total,
        **losses,
    )


class IterationTrace(NamedTuple):
    """What train(..., on_iteration) reports after each iteration's update (analysis and benchmark programs)."""

    iteration: int
    batch: Dict[str, torch.Tensor]  # collect_rollout's flat batch
    rollout_stats: dict  # collect_rollout's rollout statistics
    collect_s: float  # wall-clock seconds of collect_rollout
    physics_s: float  # of which inside the MuJoCo calls (env.physics_s)
    update_s: float  # wall-clock seconds of ppo_update


def train(run: Runtime, cfg: Config, run_dir: str, ckpt: Optional[dict], on_iteration=None, command=None) -> dict:
    """The PPO loop (rsl_rl's OnPolicyRunner.learn): rollout, update, log; every checkpoint_interval iterations and
    at the last, an evaluation (eq. 7) on the selection bank and a checkpoint. SIGINT / SIGTERM finish the current
    iteration and checkpoint it. Returns the summary (or dict(interrupted=signal, iteration=last finished))."""
    device, T, N = torch.device(run.device), cfg["num_steps"], cfg["num_envs"]
    torch.set_num_threads(run.torch_threads or os.cpu_count() or 1)
    torch.manual_seed(cfg["seed"])
    env = env_for(cfg, N, run.sim_threads, seed=cfg["seed"], device=device)
    bank = start_bank(task_of(cfg), cfg["eval_bank_size"])  # the selection bank
    eval_env = env_for(cfg, cfg["eval_bank_size"], run.sim_threads, device=device)
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    agent = agent_for(cfg, obs_dim, act_dim).to(device)
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg["learning_rate"])
    generator = torch.Generator().manual_seed(cfg["seed"])
    compiled = bool(cfg.get("compile"))  # LeanRL's torch.compile of the policy forward and the minibatch loss
    policy = torch.compile(agent.mean_and_value) if compiled else agent.mean_and_value
    losses_of = torch.compile(minibatch_losses) if compiled else minibatch_losses
    if ckpt is None:  # fresh start: every env reset, episode clocks spread over the episode (init_at_random_ep_len)
        obs, _ = env.reset()
        env.randomize_episode_clock()
        clear_run_logs(run_dir)  # nothing kept of an earlier attempt that left no checkpoint
        loop = LoopState(cfg["learning_rate"], episode_sums=np.zeros((2, N)))
    else:  # exactly where the checkpoint left off (stabilize_utils.checkpoints)
        loop, obs = resume_from(run_dir, ckpt, agent, optimizer, generator, env, device)
    obs_t, resumed_at = torch.as_tensor(obs, device=device), None if ckpt is None else loop.iteration
    log = RunLog(run_dir, cfg, METRIC_FIELDS, resumed_at, run.progress)
    buf, start_time, wall_before = rollout_storage(T, N, obs_dim, act_dim, device), time.time(), loop.wall_s
    with StopRequest() as stop:  # SIGINT / SIGTERM: finish and checkpoint this iteration, then stop
        for it in range(loop.iteration + 1, cfg["iterations"]):
            if stop_rule_met(cfg, loop.evaluations):  # cpu-long: the last evaluations are good enough (also on resume)
                break
            it_start, physics_before = time.time(), env.physics_s
            obs_t, batch, rollout = collect_rollout(agent, env, obs_t, buf, loop.episode_sums, cfg, device, policy)
            collected = time.time()
            loop.learning_rate, losses = ppo_update(
                agent, optimizer, batch, cfg, loop.learning_rate, generator, losses_of
            )
            now, physics_s = time.time(), env.physics_s - physics_before
            loop.iteration, loop.env_steps = it, loop.env_steps + T * N
            loop.returns_window = (loop.returns_window + rollout["finished_returns"])[-100:]
            wall_s, sps = wall_before + now - start_time, T * N / (now - it_start)
            row = iteration_row(loop, rollout, losses, agent, env, wall_s, sps)
            log.log_iteration(row, tagged(dict(row, physics_ms_per_step=1e3 * physics_s / T), ITERATION_TAGS))
            if on_iteration is not None:
                on_iteration(IterationTrace(it, batch, rollout, collected - it_start, physics_s, now - collected))
            evaluation, is_best = None, False
            if it % cfg["checkpoint_interval"] == 0 or it == cfg["iterations"] - 1:
                agent.eval()
                evaluation = evaluate(agent, eval_env, bank, device, cfg["action_clip"])
                agent.train()
                evaluation.update(iteration=it, env_steps=loop.env_steps, wall_s=row["wall_s"])
                is_best = is_better_evaluation(evaluation, loop.best)  # best.pt: highest dwell, then success rate
                loop.last_eval, loop.best = evaluation, dict(evaluation) if is_best else loop.best
                loop.evaluations.append(evaluation)
                log.log_evaluation(evaluation, tagged(evaluation, EVALUATION_TAGS))
            if evaluation is not None or stop.signum is not None:  # between evaluations: a checkpoint for the signal
                state = checkpoint_state(agent, optimizer, generator, env, device, cfg, loop, row["wall_s"])
                log.save_checkpoint(state, f"model_{it}.pt")
                if is_best:
                    log.save_checkpoint(state, "best.pt")
            if stop.signum is not None:
                break
            log.show_progress(row, loop)
    env.close()
    eval_env.close()
    if stop.signum is not None:
        log.close()
        return dict(interrupted=stop.signum, iteration=loop.iteration)
    wall_s = wall_before + time.time() - start_time
    return finish_run(run, cfg, run_dir, loop, wall_s, env.diverged_total, log, command)


def finish_run(
    run: Runtime, cfg: Config, run_dir: str, loop: LoopState, wall_s: float, diverged_total: int, log, command=None
) -> dict:
    """The end of a finished run: its videos (--capture-video), then summary.json: the final and the best
    evaluation, and both checkpoints replayed on the held-out test bank."""
    if run.capture_video:
        capture_videos(run_dir, log.writer, loop.iteration, loop.best["iteration"])
    log.close()
    summary = {key: cfg.get(key) for key in "task franka_target beta velocity_cap obs preset seed iterations".split()}
    summary.update(env_steps=loop.env_steps, wall_s=wall_s, final=loop.last_eval, best=loop.best)
    summary.update(diverged_total=diverged_total, run_name=os.path.basename(os.path.normpath(run_dir)))
    summary.update(machine=machine_description(), device=str(torch.device(run.device)), sim=cfg.get("sim", "mujoco"))
    if has_stopping_rule(cfg):  # cpu-long: the iteration it ended at, and whether the stopping rule ended it
        summary.update(last_iteration=loop.iteration, stop_rule_met=stop_rule_met(cfg, loop.evaluations))
    if loop.last_eval is not None:  # the headline: the paper-cadence best, chosen on the selection bank
        stats = run_statistics(loop.evaluations)
        summary.update(paper_cadence_best=stats["paper_cadence_best"], last10_median=stats["last10_median"])
        summary.update(rule_met=meets_rule(stats["paper_cadence_best"]))  # success >= 0.9 and dwell >= 5 s
        headline = stats["paper_cadence_best"]["iteration"]
        test = test_bank_evaluation(cfg, run_dir, loop.last_eval["iteration"], run.sim_threads, run.device, headline)
        summary.update(test)
    summary.update(provenance=provenance(command))  # commit, dirty tree, command line, numerics signature
    atomic_write_json(summary, os.path.join(run_dir, "summary.json"))
    return summary


def main(argv=None, on_iteration=None) -> int:
    """The command line; on_iteration: see train."""
    args = parse_cli(Args, argv)
    run = Runtime.of(args)  # each folder as its real path: one form, whatever form was given
    args = dataclasses.replace(args, runs_dir=run.runs_dir, resume=run.resume)
    try:
        cfg = resolve_config(args) if args.resume is None else resumed_config(args)
        if cfg.get("sim") == "warp":  # installed, with a device it can run on, and able to run the task's model
            import ppo_stabilize_warp

            device = ppo_stabilize_warp.check_device(args.device)  # names what is missing: CUDA torch, driver, GPU
            ppo_stabilize_warp.load_model(task_of(cfg), device, bool(cfg.get("deterministic")))
        elif args.resume is None and (cfg.get("deterministic") is not None or cfg.get("compile_env") is not None):
            raise ConfigError("--deterministic and --compile-env are for --sim warp (the C backend is deterministic)")
        torch_device(run.device)
        run_dir, ckpt, finished = prepare_run(run, cfg)
        if finished is None:
            run_lock = lock_run_folder(run_dir)  # noqa: F841 (held until exit)
            if args.resume is None:  # decide again under the lock: the folder may have moved on meanwhile
                run_dir, ckpt, finished = prepare_run(run, cfg)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if finished is not None:
        print(f"run already finished with this config: {run_dir} (summary.json); nothing to do")
        print_summary(finished, run_dir)
        return 0
    command = ["ppo_stabilize.py", *(sys.argv[1:] if argv is None else argv)]  # the summary's provenance
    summary = train(run, cfg, run_dir, ckpt, on_iteration, command)
    if "interrupted" in summary:
        name = signal.Signals(summary["interrupted"]).name
        print(
            f"{name}: stopped after iteration {summary['iteration']} (checkpointed in {run_dir}/checkpoints); resume "
            f"with the same command, or: python ppo_stabilize.py --resume {run_dir}"
        )
        return 128 + summary["interrupted"]
    print_summary(summary, run_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
