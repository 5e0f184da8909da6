"""Direct trajectory optimization of the Acrobot and Pendubot swing-up with CasADi + IPOPT (Fig. 1, Appendix B).

The paper's Section 4 ("Influence of velocity terms"): optimize 600-step open-loop trajectories with the quadratic
reward R_beta^TO = 1 - 3 (theta1^2 + theta2a^2) - beta (theta1'^2 + theta2'^2), control weight M = 0 and explicit
torque bounds, for a sweep of beta, and measure the stable dwell of each optimized trajectory (Table 4's predicate).
Appendix B: without the velocity term the objective Hessian H_f is singular; the reduced Hessian Z^T H_f Z on the
dynamics nullspace (and ker(H_f) ∩ ker(J)) tells whether that singularity survives the constraints.

    python to_ipopt.py --jobs 2                          # both plants x 10 betas x 8 starts x 4 guesses, 2 processes
    python to_ipopt.py --tasks acrobot --betas 0 1 --bank-size 2 --inits hold swing --out-dir runs/to_ipopt_small

Design (what the NLP is, exactly):
- Plant: the same MJCF as ppo_stabilize.py (assets/acrobot.xml, assets/pendubot.xml). Masses, lengths, centres of
  mass, inertias, damping, armature, gravity, torque bounds and the timestep are read through mujoco at run time;
  the manipulator equations are then derived symbolically (Lagrangian) in CasADi.
- Discretization: one control step (60 Hz) = the MJCF's semi-implicit Euler substeps (2 x 1/120 s), exactly as
  MuJoCo steps it, so an NLP trajectory is a MuJoCo trajectory up to round-off and IPOPT's constraint tolerance.
- Transcription: multiple shooting with one shooting interval per control step (states and torques are both
  decision variables, every step's dynamics is an equality constraint), sparse SX expressions.
- Objective: minimize -sum_{t=1..T} R_beta^TO(s_t) (rewards of the post-step states, as in RL); M = 0.
- Bounds: |tau| <= gear * ctrlrange (MJCF), initial state fixed, and |joint speed| <= 20 rad/s: ppo_stabilize.py
  clamps speeds there after every step, so here the clamp becomes a state bound and no optimized trajectory needs it.
- Starts: a bank of hanging-down states from ppo_stabilize.py's own sampler (theta1 = pi, every angle and speed
  perturbed by U(-0.2, 0.2)) and a fixed seed, identical for every beta.
- Initial guesses: an optimizer's answer depends on its start, so every (plant, beta, start) is solved from each of
  four guesses and each record says which ("init"): hold (the start held, zero torque), swing (angles ramped
  linearly to upright over 3 s, then held; zero torque; the same for every beta), warm-up (the previous beta's
  solution in ascending beta, from hold's at the smallest) and warm-down (descending, from hold's at the largest).
  The report gives each guess and the best over guesses (lowest objective among the valid solves of a start).
  A solve is valid when IPOPT converged and the dynamics hold to 1e-6; only valid solves enter a dwell mean, and
  every mean says how many of the starts it covers.
- Dwell: Table 4 (|theta1|, |theta2a| < 0.15 rad wrapped, |theta1'|, |theta2'| < 0.5 rad/s), longest contiguous
  run x dt (eq. 7), both by ppo_stabilize.py's definitions, measured on the NLP's own trajectory and again by
  replaying its open-loop torques in MuJoCo.

Outputs in --out-dir: config.json, records.jsonl (one line per solve, appended as it finishes, so an interrupted
sweep resumes where it stopped), records.csv, summary.json and table.md (per task, beta and guess, and the best
over guesses), dwell_vs_beta.png, and solutions/ (each solve's decision vector, so a resumed warm chain goes on from
its last solution; not committed: without it a resumed chain is solved again from its head, to the same records).
"""

import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from typing import Dict, List, Literal, Optional, Tuple, get_args

import casadi as ca
import mujoco
import numpy as np

import ppo_stabilize as ps
from stabilize_utils import ASSETS
from stabilize_utils.arrays import PhysState
from stabilize_utils.cli import ConfigError, committed_record_reason, parse_cli, real_path, unwritable_reason

Plant = Literal["acrobot", "pendubot"]  # the keys of TASK_XML
Init = Literal["hold", "swing", "warm-up", "warm-down"]
INITS = get_args(Init)  # the protocol's order: tables, ties of the best-of choice


@dataclass
class Args:
    tasks: Tuple[Plant, ...] = get_args(Plant)
    """plants to optimize (acrobot: elbow actuated; pendubot: shoulder actuated)"""
    betas: Tuple[float, ...] = (0.0, 0.01, 0.1, 0.3, 1.0, 2.0, 5.0, 10.0, 30.0, 100.0)
    """velocity weights beta of R_beta^TO (zero, small, moderate, dominant)"""
    inits: Tuple[Init, ...] = INITS
    """initial guesses, each solved for every (plant, beta, start): hold = the start state held with zero torque;
    swing = the angles ramped linearly from the start to upright over --swing-seconds, then held, zero torque (the
    same for every beta); warm-up = the previous beta's solution in ascending beta, from hold's solution at the
    smallest beta; warm-down = the same chain in descending beta, from hold's solution at the largest"""
    swing_seconds: float = 3.0
    """the swing guess's ramp duration (s)"""
    bank_size: int = 8
    """number of hanging-down initial states per task (the same bank for every beta and guess)"""
    bank_seed: int = 0
    """seed of the initial-state bank"""
    horizon: int = 600
    """control steps per trajectory (600 at 60 Hz = 10 s, as in the paper)"""
    max_iter: int = 1000
    """IPOPT iteration limit per solve"""
    tol: float = 1e-8
    """IPOPT convergence tolerance (its 'tol'; constraint violation tolerance stays IPOPT's default 1e-4 scaled)"""
    speed_bound: float = 20.0
    """joint-speed bound in rad/s (ppo_stabilize.py's clamp, as a state constraint)"""
    hessian_analysis: bool = True
    """Appendix B: reduced Hessian and ker(H_f) ∩ ker(J) at every solution (dense SVDs, ~seconds per solve)"""
    jit: bool = True
    """compile the NLP's functions with gcc (CasADi's jit; faster solves, same functions; --no-jit without a
    compiler)"""
    jobs: int = 1
    """worker processes, each solving one (plant, start) at a time; records do not depend on it"""
    out_dir: str = "runs/to_ipopt"
    """output folder; a rerun with the same config resumes, another config is refused (the committed records:
    --out-dir results/to_ipopt --overwrite)"""
    overwrite: bool = False
    """write into a folder under results/ that holds committed records (refused without it)"""
    progress: bool = True
    """show a progress bar over the solves"""
    report_only: bool = False
    """solve nothing: rewrite records.csv, summary.json, table.md and the figure from the records already in
    --out-dir (e.g. of a sweep stopped part-way, which the same command without this flag resumes)"""


# the plants of ppo_stabilize.py's task table: its MJCF, control rate, starts and success predicate
TASK_XML = {task: ps.TASKS[task].xml for task in get_args(Plant)}
CONTROL_HZ = ps.TASKS["acrobot"].control_hz  # Table 1: 60 Hz, both plants
assert all(ps.TASKS[task].control_hz == CONTROL_HZ for task in TASK_XML)


# ----------------------------------------------------------------------------------------------------------------
# Plant: parameters read from the MJCF through mujoco, manipulator equations derived in CasADi
# ----------------------------------------------------------------------------------------------------------------
@dataclass
class Plant:
    name: str
    model: mujoco.MjModel
    substeps: int  # MuJoCo timesteps per control step
    h: float  # MuJoCo timestep
    tau_max: np.ndarray  # torque bound per joint (0 for a passive joint)
    gear: np.ndarray  # actuator gear per joint (ctrl = tau / gear), 0 for a passive joint
    step: ca.Function  # (s, tau) -> s' over one control step


def load_plant(task: str, model: Optional[mujoco.MjModel] = None) -> Plant:
    """Read a planar two-link chain (two hinges about y, one motor) from its MJCF and build its discrete dynamics."""
    if model is None:
        model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, TASK_XML[task]))
    m = model
    if m.nq != 2 or m.nv != 2 or m.nu != 1 or m.nbody != 3:
        raise ConfigError(f"{task}: expected a two-link chain with one motor, got nq={m.nq} nu={m.nu}")
    if not (np.allclose(m.jnt_axis, [0, 1, 0]) and np.all(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)):
        raise ConfigError(f"{task}: both joints must be hinges about y")
    if m.opt.integrator != mujoco.mjtIntegrator.mjINT_EULER:
        raise ConfigError(f"{task}: the CasADi model reproduces MuJoCo's Euler integrator only")
    if (
        not np.allclose(m.jnt_pos, 0)
        or not np.allclose(m.body_iquat[1:], [1, 0, 0, 0])
        or not np.allclose(m.body_quat[1:], [1, 0, 0, 0])
    ):
        raise ConfigError(f"{task}: link frames and inertia frames must be unrotated")
    substeps = int(round(1.0 / (CONTROL_HZ * m.opt.timestep)))
    gear = np.zeros(2)
    tau_max = np.zeros(2)
    joint = m.actuator_trnid[0, 0]
    gear[joint] = m.actuator_gear[0, 0]
    tau_max[joint] = gear[joint] * np.abs(m.actuator_ctrlrange[0]).max()

    # Lagrangian of the chain in the x-z plane. A hinge about y by angle a maps (x, z) to
    # (x cos a + z sin a, -x sin a + z cos a); qpos = 0 has both links pointing up (+z).
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)

    def rotate(v, a):
        return ca.vertcat(v[0] * ca.cos(a) + v[1] * ca.sin(a), -v[0] * ca.sin(a) + v[1] * ca.cos(a))

    g = -m.opt.gravity[2]
    origin, angle = ca.SX.zeros(2), 0
    kinetic, potential = 0, 0
    for b, j in ((1, 0), (2, 1)):  # body 1 = link1 (shoulder), body 2 = link2 (elbow)
        angle = angle + q[j]
        origin = origin + rotate(m.body_pos[b][[0, 2]], angle - q[j])  # joint position, in the parent's frame
        com = origin + rotate(m.body_ipos[b][[0, 2]], angle)
        com_velocity = ca.jtimes(com, q, qd)
        omega = qd[0] if j == 0 else qd[0] + qd[1]
        kinetic += 0.5 * m.body_mass[b] * ca.sumsqr(com_velocity) + 0.5 * m.body_inertia[b][1] * omega**2
        potential += m.body_mass[b] * g * com[1]
    lagrangian_grad_qd = ca.gradient(kinetic, qd)
    mass_matrix = ca.jacobian(lagrangian_grad_qd, qd) + ca.diag(m.dof_armature)
    bias = ca.jtimes(lagrangian_grad_qd, q, qd) - ca.gradient(kinetic, q) + ca.gradient(potential, q)

    # One MuJoCo Euler substep: damping is integrated implicitly, (M + h D) qacc = tau - bias - D qd,
    # then qd += h qacc and q += h qd (semi-implicit).
    h = m.opt.timestep
    tau = ca.SX.sym("tau", 2)
    damping = ca.diag(m.dof_damping)
    qacc = ca.solve(mass_matrix + h * damping, tau - bias - ca.mtimes(damping, qd))
    qd_next = qd + h * qacc
    substep = ca.Function("substep", [ca.vertcat(q, qd), tau], [ca.vertcat(q + h * qd_next, qd_next)])
    s, a = ca.SX.sym("s", 4), ca.SX.sym("a", 2)
    s_next = s
    for _ in range(substeps):
        s_next = substep(s_next, a)
    step = ca.Function("step", [s, a], [s_next]).expand()
    return Plant(task, model, substeps, h, tau_max, gear, step)


def mujoco_replay(plant: Plant, s0: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """Open-loop replay of joint torques (T, 2) in MuJoCo from s0; returns the post-step states (T, 4)."""
    d = mujoco.MjData(plant.model)
    d.qpos[:], d.qvel[:] = s0[:2], s0[2:]
    joint = plant.model.actuator_trnid[0, 0]
    states = np.empty((len(torques), 4))
    for t, tau in enumerate(torques):
        d.ctrl[0] = tau[joint] / plant.gear[joint]
        for _ in range(plant.substeps):
            mujoco.mj_step(plant.model, d)
        states[t, :2], states[t, 2:] = d.qpos, d.qvel
        if not np.all(np.isfinite(states[t])):
            states[t:] = np.nan
            break
    return states


def hanging_bank(task: str, size: int, seed: int) -> np.ndarray:
    """Initial states (theta1, theta2, theta1', theta2') near hanging down: ppo_stabilize.py's own start sampler of
    the task (the same for both plants), drawn from np.random.default_rng(seed)."""
    qpos, qvel, _ = ps.TASKS[task].sample_initial(np.random.default_rng(seed), size)
    return np.concatenate([qpos, qvel], axis=1)


# ----------------------------------------------------------------------------------------------------------------
# Reward, success predicate and dwell
# ----------------------------------------------------------------------------------------------------------------
def reward_to(s, beta):
    """Section 4: R_beta^TO = 1 - 3 (theta1^2 + theta2a^2) - beta (theta1'^2 + theta2'^2), theta2a = theta1 + theta2.
    s: states as columns (4, N), numpy or CasADi; returns (1, N). The angles are not wrapped: the quadratic reward
    has its unique maximum at the upright state 0."""
    theta1, theta2a = s[0, :], s[0, :] + s[1, :]
    return 1 - 3 * (theta1**2 + theta2a**2) - beta * (s[2, :] ** 2 + s[3, :] ** 2)


def inside_success_set(task: str, states: np.ndarray) -> np.ndarray:
    """Table 4 (Acrobot / Pendubot), ppo_stabilize.py's predicate of the task: |theta1|, |theta2a| < 0.15 rad
    (wrapped) and |theta1'|, |theta2'| < 0.5 rad/s. states: (T, 4); NaN rows (a diverged replay) are outside."""
    none = np.zeros((len(states), 0))
    return ps.TASKS[task].success(PhysState(states[:, :2], states[:, 2:], none, none))


def dwell_and_success(task: str, states: np.ndarray) -> Tuple[float, bool]:
    """eq. 7 of one trajectory (T, 4), by ppo_stabilize.py's success_metrics: (dwell in s, whether it ever enters
    the success set), at the task's control period."""
    metrics = ps.success_metrics(inside_success_set(task, states)[:, None], 1.0 / CONTROL_HZ)
    return metrics["dwell"], metrics["success_rate"] > 0


# ----------------------------------------------------------------------------------------------------------------
# The NLP: multiple shooting over the horizon
# ----------------------------------------------------------------------------------------------------------------
class SwingUpNLP:
    """Decision vector w = [s_0, a_0, s_1, a_1, ..., s_T] (Appendix B's ordering), a_t = the actuated joint's torque.
    Constraints g_t = step(s_t, a_t) - s_{t+1} = 0, t = 0..T-1; s_0 fixed by bounds."""

    def __init__(
        self,
        plant: Plant,
        horizon: int,
        speed_bound: float,
        max_iter: int,
        tol: float,
        jit: bool = False,
        ipopt_options: Optional[dict] = None,
    ):
        self.plant, self.T = plant, horizon
        self.actuated = int(np.flatnonzero(plant.tau_max)[0])
        n = 4 * (horizon + 1) + horizon
        # MX graph over one mapped step function: derivatives are taken once per step function, not 600 times, and
        # the generated C code (jit) stays small
        w = ca.MX.sym("w", n)
        self.state_index = np.array([[5 * t + k for k in range(4)] for t in range(horizon + 1)])  # (T+1, 4)
        self.action_index = np.array([5 * t + 4 for t in range(horizon)])
        blocks = ca.reshape(w[: 5 * horizon], 5, horizon)  # column t = [s_t; a_t]
        states = ca.horzcat(blocks[:4, :], w[5 * horizon :])
        actions = blocks[4, :]
        torque_rows = [ca.MX.zeros(1, horizon)] * 2
        torque_rows[self.actuated] = actions
        stepped = plant.step.map(horizon)(states[:, :-1], ca.vertcat(*torque_rows))
        constraints = ca.vec(stepped - states[:, 1:])
        self.beta = ca.MX.sym("beta")
        objective = -ca.sum2(reward_to(states[:, 1:], self.beta))
        nlp = {"x": w, "p": self.beta, "f": objective, "g": constraints}
        options = {
            "ipopt.max_iter": max_iter,
            "ipopt.tol": tol,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": False,
            "ipopt.hessian_approximation": "exact",
            **{f"ipopt.{key}": value for key, value in (ipopt_options or {}).items()},  # benchmarks only
        }
        if jit:  # compile the NLP's functions with the system C compiler (same functions, ~5x faster solves)
            build, cwd = tempfile.mkdtemp(prefix="to_ipopt_jit_"), os.getcwd()
            options.update(
                jit=True,
                compiler="shell",
                jit_cleanup=False,
                jit_options={"flags": ["-O2"], "verbose": False, "directory": build, "cleanup": False},
            )
            os.chdir(build)  # CasADi writes the generated C source into the working directory
            try:
                self.solver = ca.nlpsol("swingup", "ipopt", nlp, options)
            finally:
                os.chdir(cwd)
                shutil.rmtree(build, ignore_errors=True)  # the compiled library is loaded already
        else:
            self.solver = ca.nlpsol("swingup", "ipopt", nlp, options)
        self.n_w, self.n_g = n, constraints.shape[0]
        self.lbx, self.ubx = -np.inf * np.ones(n), np.inf * np.ones(n)
        self.lbx[self.state_index[:, 2:]], self.ubx[self.state_index[:, 2:]] = -speed_bound, speed_bound
        self.lbx[self.action_index] = -plant.tau_max[self.actuated]
        self.ubx[self.action_index] = plant.tau_max[self.actuated]
        # Appendix B: objective Hessian H_f(beta) and dynamics Jacobian J(w)
        self.hessian_f = ca.Function("H_f", [w, self.beta], [ca.hessian(objective, w)[0]])
        self.jacobian_g = ca.Function("J", [w], [ca.jacobian(constraints, w)])
        self.constraint_fn = ca.Function("g", [w], [constraints])
        self.objective_fn = ca.Function("f", [w, self.beta], [objective])

    def initial_guess(self, s0: np.ndarray) -> np.ndarray:
        """The hold guess: the start state held for the whole horizon, zero torque."""
        w0 = np.zeros(self.n_w)
        w0[self.state_index] = s0
        return w0

    def swing_guess(self, s0: np.ndarray, ramp_steps: int) -> np.ndarray:
        """The swing guess: both joint angles ramped linearly from the start to upright (0) over ramp_steps control
        steps at the constant speed of the ramp, then held upright at rest; zero torque. It does not depend on beta."""
        ramp_steps = max(1, min(ramp_steps, self.T))
        t = np.arange(self.T + 1)[:, None]
        angles = s0[:2] * np.clip(1.0 - t / ramp_steps, 0.0, 1.0)
        speeds = np.where((t >= 1) & (t <= ramp_steps), -s0[:2] * CONTROL_HZ / ramp_steps, 0.0)
        w0 = np.zeros(self.n_w)
        w0[self.state_index] = np.concatenate([angles, speeds], axis=1)
        w0[self.state_index[0]] = s0
        return w0

    def bounds(self, s0: np.ndarray) -> dict:
        lbx, ubx = self.lbx.copy(), self.ubx.copy()
        lbx[self.state_index[0]] = ubx[self.state_index[0]] = s0
        return dict(lbx=lbx, ubx=ubx, lbg=0, ubg=0)

    def solve(self, s0: np.ndarray, beta: float, w0: np.ndarray) -> dict:
        bounds = self.bounds(s0)
        start = time.perf_counter()
        result = self.solver(x0=w0, p=beta, **bounds)
        wall = time.perf_counter() - start
        stats = self.solver.stats()
        w = np.asarray(result["x"]).ravel()
        regularization = np.asarray(stats["iterations"]["regularization_size"], dtype=float)
        regularized = regularization[regularization > 0]
        return dict(
            w=w,
            status=stats["return_status"],
            success=bool(stats["success"]),
            iterations=int(stats["iter_count"]),
            wall_s=wall,
            objective=float(result["f"]),
            max_dynamics_violation=float(np.abs(np.asarray(self.constraint_fn(w))).max()),
            regularized_iterations=int(regularized.size),
            regularization_max=float(regularized.max()) if regularized.size else 0.0,
            regularization_median=float(np.median(regularized)) if regularized.size else 0.0,
        )

    def trajectory(self, w: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(post-step states (T, 4), joint torques (T, 2)) of a decision vector."""
        torques = np.zeros((self.T, 2))
        torques[:, self.actuated] = w[self.action_index]
        return w[self.state_index[1:]], torques

    def free_columns(self) -> np.ndarray:
        """Decision variables that are not fixed by bounds: everything but s_0."""
        return np.setdiff1d(np.arange(self.n_w), self.state_index[0])


def nullspace_basis(jacobian: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """Orthonormal basis Z (n, n - rank J) of ker J: the trailing columns of Q in a QR of J^T when J has full row
    rank (the dynamics Jacobian always has: each constraint holds a -I block on s_{t+1}); an SVD otherwise. The QR
    is Householder's, restricted to the band of J^T (multiple shooting couples only neighbouring steps), so it costs
    O(n * band^2) instead of a dense QR's O(n^3); it spans the same subspace as numpy's complete QR."""
    m, n = jacobian.shape
    if 0 < m < n:
        basis = banded_qr_nullspace(jacobian.T, rtol)
        if basis is not None:
            return basis
    _, sv, vt = np.linalg.svd(jacobian, full_matrices=True)
    rank = int((sv > rtol * max(sv.max(initial=0.0), 1e-300)).sum())
    return vt[rank:].T


def banded_qr_nullspace(a: np.ndarray, rtol: float) -> Optional[np.ndarray]:
    """Q[:, k:] of a Householder QR of a (n, k), n > k, working on each column's row window only; None when a has
    an all-zero column or R has a diagonal entry <= rtol x its largest (rank deficient: the caller uses an SVD)."""
    n, k = a.shape
    nonzero = a != 0
    if not nonzero.any(axis=0).all():
        return None
    # rows of column j that a reflection can reach: j .. last[j] (fill-in stays inside the cumulative profiles)
    last = np.maximum.accumulate(n - 1 - np.argmax(nonzero[::-1], axis=0))
    last_col = np.maximum.accumulate(np.where(nonzero.any(axis=1), k - 1 - np.argmax(nonzero[:, ::-1], axis=1), 0))
    r = a.astype(float, copy=True)
    reflectors, diagonal = [], np.empty(k)
    for j in range(k):
        hi, right = max(last[j], j) + 1, last_col[max(last[j], j)] + 1
        x = r[j:hi, j]
        norm = np.linalg.norm(x)
        alpha = -norm if x[0] >= 0 else norm
        v = x.copy()
        v[0] -= alpha
        vnorm2 = v @ v
        diagonal[j] = abs(alpha)
        if vnorm2 > 0:
            r[j:hi, j:right] -= np.outer(v, (2.0 / vnorm2) * (v @ r[j:hi, j:right]))
        reflectors.append((j, hi, v, vnorm2))
    if diagonal.min() <= rtol * diagonal.max():
        return None
    basis = np.zeros((n, n - k))
    basis[k:] = np.eye(n - k)
    for j, hi, v, vnorm2 in reversed(reflectors):  # Q [0; I] = H_0 H_1 ... H_{k-1} [0; I]
        if vnorm2 > 0:
            basis[j:hi] -= np.outer(v, (2.0 / vnorm2) * (v @ basis[j:hi]))
    return basis


def nullspace_analysis(hessian: np.ndarray, jacobian: np.ndarray, rtol: float = 1e-9, smallest: int = 5) -> dict:
    """Appendix B: with Z an orthonormal basis of ker(J), the spectrum of the reduced Hessian Z^T H Z and
    dim(ker(H) ∩ ker(J)) = n - rank([H; J]). Ranks use singular values > rtol x the largest."""
    basis = nullspace_basis(jacobian, rtol)
    rows, cols = np.nonzero(hessian)  # H_f is sparse (2x2 angle blocks, diagonal speeds): H Z from its entries
    hessian_basis = np.zeros_like(basis)
    np.add.at(hessian_basis, rows, hessian[rows, cols][:, None] * basis[cols])
    reduced = basis.T @ hessian_basis
    sv_reduced = np.linalg.svd(reduced, compute_uv=False) if basis.shape[1] else np.zeros(0)
    # ker(H) ∩ ker(J) = {Z y : H Z y = 0}, so its dimension is dim ker(J) - rank(H Z)
    sv_hz = np.linalg.svd(hessian_basis, compute_uv=False) if basis.shape[1] else np.zeros(0)
    rank_hz = int((sv_hz > rtol * max(np.abs(hessian).max(), 1e-300)).sum())
    largest = sv_reduced.max() if sv_reduced.size else 0.0
    return dict(
        nullspace_dim=int(basis.shape[1]),
        kernel_intersection_dim=int(basis.shape[1] - rank_hz),
        reduced_hessian_smallest_sv=[float(v) for v in np.sort(sv_reduced)[:smallest]],
        reduced_hessian_largest_sv=float(largest),
        reduced_hessian_condition=float(largest / sv_reduced.min())
        if sv_reduced.size and sv_reduced.min() > 0
        else math.inf,
    )


def dense(matrix: ca.DM) -> np.ndarray:
    """A sparse CasADi matrix as a dense numpy array (from its triplets: much faster than DM.full() here)."""
    rows, cols = matrix.sparsity().get_triplet()
    out = np.zeros(matrix.shape)
    out[rows, cols] = np.array(matrix.nonzeros())
    return out


def analyze_solution(nlp: SwingUpNLP, w: np.ndarray, beta: float) -> dict:
    """Appendix B at one solution, on the free variables (s_0 is fixed by bounds and leaves the problem)."""
    free = nlp.free_columns()
    hessian = dense(nlp.hessian_f(w, beta))[np.ix_(free, free)]
    jacobian = dense(nlp.jacobian_g(w))[:, free]
    return nullspace_analysis(hessian, jacobian)


# ----------------------------------------------------------------------------------------------------------------
# The sweep: every task x start x beta, records appended as they finish
# ----------------------------------------------------------------------------------------------------------------
def validate(args: Args):
    unknown = [t for t in args.tasks if t not in TASK_XML]
    if unknown or not args.tasks:
        raise ConfigError(f"--tasks {' '.join(unknown) or '(empty)'}: allowed are {', '.join(TASK_XML)}")
    bad = [b for b in args.betas if not (b >= 0 and math.isfinite(b))]
    if bad or not args.betas:
        raise ConfigError(f"--betas {' '.join(map(str, bad)) or '(empty)'}: every beta must be a finite number >= 0")
    if len(set(args.betas)) != len(args.betas):
        raise ConfigError(f"--betas {' '.join(map(str, args.betas))}: each beta at most once")
    unknown = [i for i in args.inits if i not in INITS]
    if unknown or not args.inits or len(set(args.inits)) != len(args.inits):
        raise ConfigError(f"--inits {' '.join(args.inits) or '(empty)'}: each of {', '.join(INITS)} at most once")
    for name in ("bank_size", "horizon", "max_iter", "jobs"):
        if getattr(args, name) < 1:
            raise ConfigError(f"--{name.replace('_', '-')} {getattr(args, name)}: must be >= 1")
    if not args.tol > 0 or not args.speed_bound > 0 or not args.swing_seconds > 0:
        raise ConfigError(
            f"--tol {args.tol} / --speed-bound {args.speed_bound} / --swing-seconds "
            f"{args.swing_seconds}: all must be > 0"
        )
    if args.jit and shutil.which("gcc") is None:
        raise ConfigError("--jit needs the C compiler gcc on PATH; install it or pass --no-jit")
    problem = unwritable_reason(args.out_dir)
    if problem:
        raise ConfigError(f"--out-dir {args.out_dir}: {problem}")
    problem = committed_record_reason(args.out_dir, ("config.json", "records.jsonl", "summary.json"), args.overwrite)
    if problem:
        raise ConfigError(f"--out-dir {args.out_dir}: {problem} (nothing was written)")


def sweep_config(args: Args) -> dict:
    """Everything that determines the records (the output folder, jobs and progress bar do not)."""
    cfg = asdict(args)
    for runtime in ("out_dir", "overwrite", "progress", "jobs", "report_only"):
        cfg.pop(runtime)
    cfg["tasks"], cfg["betas"], cfg["inits"] = list(cfg["tasks"]), list(cfg["betas"]), list(cfg["inits"])
    return cfg


def open_out_dir(args: Args) -> List[dict]:
    """Create or reopen the output folder; returns the records already there (same config) or refuses."""
    cfg = sweep_config(args)
    config_path = os.path.join(args.out_dir, "config.json")
    if os.path.exists(config_path):
        with open(config_path) as f:
            old = json.load(f)
        if old != cfg:
            changed = sorted(k for k in set(old) | set(cfg) if old.get(k) != cfg.get(k))
            raise ConfigError(
                f"--out-dir {args.out_dir} holds a sweep with other settings ({', '.join(changed)}); "
                f"choose another --out-dir"
            )
        return read_records(args.out_dir)
    os.makedirs(args.out_dir, exist_ok=True)
    with open(config_path + ".tmp", "w") as f:
        json.dump(cfg, f, indent=2)
    os.replace(config_path + ".tmp", config_path)
    open(os.path.join(args.out_dir, "records.jsonl"), "a").close()
    return []


def read_records(out_dir: str) -> List[dict]:
    with open(os.path.join(out_dir, "records.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def solve_one(nlp: SwingUpNLP, s0: np.ndarray, beta: float, w0: np.ndarray, analyze: bool) -> Tuple[dict, np.ndarray]:
    """One IPOPT solve and every measurement of its record (dwell, replay, Appendix B); returns (record, solution)."""
    out = nlp.solve(s0, beta, w0)
    w = out.pop("w")
    states, torques = nlp.trajectory(w)
    replay = mujoco_replay(nlp.plant, s0, torques)
    (dwell_nlp, success_nlp), (dwell_replay, success_replay) = (
        dwell_and_success(nlp.plant.name, x) for x in (states, replay)
    )
    record = dict(
        out,
        beta=beta,
        dwell_nlp_s=dwell_nlp,
        dwell_replay_s=dwell_replay,
        success_nlp=success_nlp,
        success_replay=success_replay,
        replay_max_state_error=float(np.nanmax(np.abs(replay - states))) if np.isfinite(replay).all() else math.inf,
        final_state=[float(v) for v in states[-1]],
    )
    if analyze:
        record.update(analyze_solution(nlp, w, beta))
    return record, w


def chain(init: str, betas) -> List[float]:
    """The order in which a guess visits the betas: a warm chain ascending or descending, the others ascending."""
    return sorted(betas, reverse=(init == "warm-down"))


class StartSolver:
    """Every guess x beta for one (plant, start). Solutions are cached in <out-dir>/solutions/ (not committed) so a
    resumed warm chain continues from its last solution; without the cache the chain is solved again from its head
    (not recorded again; IPOPT is deterministic, so the records are the same)."""

    def __init__(self, args: Args, task: str, start: int, s0: np.ndarray, done: Dict[tuple, dict], log=print):
        self.args, self.task, self.start, self.s0, self.done, self.log = args, task, start, s0, done, log
        self.nlp = nlp_for(args, task)
        self.solutions: Dict[tuple, np.ndarray] = {}
        self.cache = os.path.join(args.out_dir, "solutions")
        self.records_path = os.path.join(args.out_dir, "records.jsonl")
        self.new: List[dict] = []
        self.unrecorded: Dict[tuple, dict] = {}  # solves made only to rebuild a warm start or a chain's head

    def cache_path(self, init: str, beta: float) -> str:
        return os.path.join(self.cache, f"{self.task}_start{self.start}_{init}_beta{beta!r}.npy")

    def guess(self, init: str, beta: float) -> Tuple[np.ndarray, str]:
        """(initial guess, where it came from) of one solve."""
        if init == "hold":
            return self.nlp.initial_guess(self.s0), "hold"
        if init == "swing":
            return self.nlp.swing_guess(self.s0, round(self.args.swing_seconds * CONTROL_HZ)), "swing"
        order = chain(init, self.args.betas)
        previous = order[order.index(beta) - 1]
        return self.solution(init, previous), f"{init} beta={previous:g}"

    def solution(self, init: str, beta: float) -> np.ndarray:
        key = (init, beta)
        if key not in self.solutions:
            if os.path.exists(self.cache_path(init, beta)):
                self.solutions[key] = np.load(self.cache_path(init, beta))
            else:
                self.solve(init, beta)
        return self.solutions[key]

    def is_head(self, init: str, beta: float) -> bool:
        return init in ("warm-up", "warm-down") and chain(init, self.args.betas)[0] == beta

    def solve(self, init: str, beta: float):
        """Solve (init, beta), record it unless it is recorded already or its guess was not asked for, and keep
        its solution."""
        key = (init, beta)
        if self.is_head(init, beta):  # a warm chain starts from hold's solve at its first beta: the same solve
            self.solutions[key] = self.solution("hold", beta)
            if key not in self.done:
                base = self.done.get(("hold", beta)) or self.unrecorded.get(("hold", beta))
                if base is None:  # hold's solution came from the cache but hold itself is not recorded
                    self.solve("hold", beta)
                    base = self.done.get(("hold", beta)) or self.unrecorded[("hold", beta)]
                self.write(dict(base, init=init, guess_from="hold"))
            return
        w0, source = self.guess(init, beta)
        record, w = solve_one(self.nlp, self.s0, beta, w0, self.args.hessian_analysis and key not in self.done)
        self.solutions[key] = w
        os.makedirs(self.cache, exist_ok=True)
        tmp = self.cache_path(init, beta)[:-4] + f".tmp{os.getpid()}.npy"
        np.save(tmp, w)
        os.replace(tmp, self.cache_path(init, beta))
        record = dict(
            task=self.task,
            start=self.start,
            init=init,
            guess_from=source,
            initial_state=[float(v) for v in self.s0],
            **record,
        )
        if key not in self.done and init in self.args.inits:
            self.write(record)
        else:
            self.unrecorded[key] = record

    def write(self, record: dict):
        # one os.write of a whole line on an O_APPEND descriptor: parallel workers never interleave lines
        fd = os.open(self.records_path, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, (json.dumps(record) + "\n").encode())
        finally:
            os.close(fd)
        self.done[(record["init"], record["beta"])] = record
        self.new.append(record)
        self.log(
            f"{self.task} start {self.start} {record['init']} beta {record['beta']:g}: {record['status']} in "
            f"{record['iterations']} it {record['wall_s']:.1f} s, dwell {record['dwell_nlp_s']:.2f} s "
            f"(replay {record['dwell_replay_s']:.2f} s)"
        )

    def run(self) -> List[dict]:
        for init in self.args.inits:
            for beta in chain(init, self.args.betas):
                if (init, beta) not in self.done:
                    self.solve(init, beta)
        return self.new


_NLPS: Dict[tuple, SwingUpNLP] = {}


def nlp_for(args: Args, task: str) -> SwingUpNLP:
    """One NLP per (plant, settings) per process (building it takes seconds)."""
    key = (task, args.horizon, args.speed_bound, args.max_iter, args.tol, args.jit)
    if key not in _NLPS:
        _NLPS[key] = SwingUpNLP(load_plant(task), args.horizon, args.speed_bound, args.max_iter, args.tol, args.jit)
    return _NLPS[key]


def solve_start(job) -> List[dict]:
    args, task, start, s0, done = job
    return StartSolver(args, task, start, s0, done, log=lambda m: print(m, flush=True)).run()


def run_sweep(args: Args, records: List[dict], log=print) -> List[dict]:
    """Every (plant, start) is one job: its guesses and betas in a fixed order. --jobs > 1 runs jobs in worker
    processes; each record is appended to records.jsonl as it finishes, so an interrupted sweep resumes."""
    jobs = []
    for task in args.tasks:
        for start, s0 in enumerate(hanging_bank(task, args.bank_size, args.bank_seed)):  # the same for both plants
            done = {(r["init"], r["beta"]): r for r in records if r["task"] == task and r["start"] == start}
            if any((i, b) not in done for i in args.inits for b in args.betas):
                jobs.append((args, task, start, s0, done))
    total = len(args.tasks) * args.bank_size * len(args.betas) * len(args.inits)
    bar = None
    if args.progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=len(records), unit="solve", dynamic_ncols=True)
    if args.jobs == 1:
        for job in jobs:
            new = StartSolver(*job, log=bar.write if bar is not None else log).run()
            if bar is not None:
                bar.update(len(new))
    else:
        import multiprocessing

        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            for new in pool.imap_unordered(solve_start, jobs):
                if bar is not None:
                    bar.update(len(new))
    if bar is not None:
        bar.close()
    return read_records(args.out_dir)


# ----------------------------------------------------------------------------------------------------------------
# Report: CSV of every record; per plant, beta and guess (and the best over guesses): dwell, feasibility, cost
# ----------------------------------------------------------------------------------------------------------------
CSV_FIELDS = (
    "task",
    "start",
    "init",
    "beta",
    "guess_from",
    "status",
    "success",
    "valid",
    "iterations",
    "wall_s",
    "objective",
    "max_dynamics_violation",
    "regularized_iterations",
    "regularization_max",
    "regularization_median",
    "dwell_nlp_s",
    "dwell_replay_s",
    "success_nlp",
    "success_replay",
    "replay_max_state_error",
    "nullspace_dim",
    "kernel_intersection_dim",
    "reduced_hessian_condition",
    "reduced_hessian_min_sv",
)


FEASIBLE = 1e-6  # max |dynamics residual| for an NLP trajectory to count as a trajectory of the plant


def is_valid(record: dict) -> bool:
    """A solve counts in a dwell mean only if IPOPT converged (not the iteration limit, not infeasible) and its
    trajectory satisfies the dynamics to FEASIBLE."""
    return bool(record["success"]) and record["max_dynamics_violation"] <= FEASIBLE


def best_over_guesses(group: List[dict]) -> Optional[dict]:
    """The valid solve with the lowest objective among one start's guesses (ties: the first in INITS order)."""
    valid = [r for r in group if is_valid(r)]
    return min(valid, key=lambda r: (r["objective"], INITS.index(r["init"]))) if valid else None


def aggregate(group: List[dict], n_starts: int) -> dict:
    """Means over the valid solves of one (plant, beta, guess); n and valid count mark what was left out."""
    valid = [r for r in group if is_valid(r)]
    row = dict(
        n=n_starts,
        n_solves=len(group),
        n_valid=len(valid),
        valid_fraction=len(valid) / n_starts,
        solved_fraction=float(np.mean([r["success"] for r in group])) if group else 0.0,
        feasible_fraction=float(np.mean([r["max_dynamics_violation"] <= FEASIBLE for r in group])) if group else 0.0,
    )
    for key in ("dwell_nlp", "dwell_replay"):
        values = np.array([r[f"{key}_s"] for r in valid])
        row[f"{key}_mean"] = float(values.mean()) if valid else None
        row[f"{key}_std"] = float(values.std()) if valid else None  # population std over starts
    row["mean_iterations"] = float(np.mean([r["iterations"] for r in group])) if group else None
    row["mean_wall_s"] = float(np.mean([r["wall_s"] for r in group])) if group else None
    conds = [r["reduced_hessian_condition"] for r in valid if "reduced_hessian_condition" in r]
    row["median_reduced_hessian_condition"] = float(np.median(conds)) if conds else None
    dims = [r["kernel_intersection_dim"] for r in valid if "kernel_intersection_dim" in r]
    row["max_kernel_intersection_dim"] = int(max(dims)) if dims else None
    return row


def summarize(records: List[dict]) -> Dict[str, List[dict]]:
    """Per task and beta: one row per guess and a 'best' row (per start, the valid solve of lowest objective over
    the guesses; 'chosen' counts which guess gave it)."""
    summary: Dict[str, List[dict]] = {}
    for task in sorted({r["task"] for r in records}):
        ours = [r for r in records if r["task"] == task]
        starts = sorted({r["start"] for r in ours})
        inits = [i for i in INITS if any(r["init"] == i for r in ours)]
        rows = []
        for beta in sorted({r["beta"] for r in ours}):
            at_beta = [r for r in ours if r["beta"] == beta]
            for init in inits:
                group = [r for r in at_beta if r["init"] == init]
                rows.append(dict(beta=beta, init=init, **aggregate(group, len(starts))))
            best = [best_over_guesses([r for r in at_beta if r["start"] == s]) for s in starts]
            chosen = [b for b in best if b is not None]
            row = dict(beta=beta, init="best", **aggregate(chosen, len(starts)))
            row["n_solves"] = len({r["start"] for r in at_beta})  # starts with at least one solve at this beta
            row["chosen"] = {i: sum(b["init"] == i for b in chosen) for i in inits}
            rows.append(row)
        summary[task] = rows
    return summary


def format_table(summary: Dict[str, List[dict]]) -> str:
    """Markdown tables: dwell per guess and best-of, then iterations / solve time and cond(Z^T H_f Z) per guess."""

    def dwell(row, key="dwell_nlp"):
        if row[f"{key}_mean"] is None:
            return f"— ({row['n_valid']}/{row['n_solves']})"
        return f"{row[f'{key}_mean']:.2f} ± {row[f'{key}_std']:.2f} ({row['n_valid']}/{row['n_solves']})"

    lines = []
    for task, rows in summary.items():
        inits = [r["init"] for r in rows if r["beta"] == rows[0]["beta"] and r["init"] != "best"]
        by = {(r["beta"], r["init"]): r for r in rows}
        betas = sorted({r["beta"] for r in rows})
        lines += [
            f"### {task}: NLP dwell (s), mean ± std over the valid solves (valid / solves; best of "
            f"guesses: starts with a valid solve / starts solved)",
            "",
            "| β | " + " | ".join(inits) + " | best of guesses | best: replay dwell | best: chosen guesses |",
            "|---" * (len(inits) + 4) + "|",
        ]
        for b in betas:
            best = by[(b, "best")]
            chosen = ", ".join(f"{i} {n}" for i, n in best["chosen"].items() if n)
            lines.append(
                f"| {b:g} | "
                + " | ".join(dwell(by[(b, i)]) for i in inits)
                + f" | {dwell(best)} | {dwell(best, 'dwell_replay')} | {chosen or '—'} |"
            )
        lines += [
            "",
            f"### {task}: mean IPOPT iterations / mean solve time (s) / median cond(ZᵀH_fZ) of valid solves",
            "",
            "| β | " + " | ".join(inits) + " |",
            "|---" * (len(inits) + 1) + "|",
        ]
        for b in betas:
            cells = []
            for i in inits:
                r = by[(b, i)]
                cond = r["median_reduced_hessian_condition"]
                if r["mean_iterations"] is None:
                    cells.append("—")
                    continue
                cells.append(
                    f"{r['mean_iterations']:.0f} / {r['mean_wall_s']:.1f} / {'—' if cond is None else f'{cond:.1e}'}"
                )
            lines.append(f"| {b:g} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_report(records: List[dict], out_dir: str) -> dict:
    import csv

    order = {i: k for k, i in enumerate(INITS)}
    records = sorted(records, key=lambda r: (r["task"], order[r["init"]], r["start"], r["beta"]))
    with open(os.path.join(out_dir, "records.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        writer.writeheader()
        for r in records:
            row = dict(r, valid=is_valid(r))
            if r.get("reduced_hessian_smallest_sv"):
                row["reduced_hessian_min_sv"] = r["reduced_hessian_smallest_sv"][0]
            writer.writerow(row)
    summary = summarize(records)
    with open(os.path.join(out_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    with open(os.path.join(out_dir, "table.md"), "w") as f:
        f.write(format_table(summary))
    plot_dwell(summary, os.path.join(out_dir, "dwell_vs_beta.png"))
    return summary


def plot_dwell(summary: Dict[str, List[dict]], path: str):
    """Fig. 1: per plant, the mean NLP dwell over the valid solves vs beta, one curve per guess and the best over
    guesses (hollow markers: some solves of that point were not valid and are left out), and the mean IPOPT
    iterations below (symlog x so that beta = 0 shows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(summary), figsize=(5.5 * len(summary), 6.4), squeeze=False, sharex="col")
    styles = {
        "hold": ("C0", "o"),
        "swing": ("C1", "s"),
        "warm-up": ("C2", "^"),
        "warm-down": ("C3", "v"),
        "best": ("k", "D"),
    }
    for col, (task, rows) in enumerate(summary.items()):
        for init in [i for i in (*INITS, "best") if any(r["init"] == i for r in rows)]:
            ours = [r for r in rows if r["init"] == init]
            beta = np.array([r["beta"] for r in ours])
            dwell = np.array([np.nan if r["dwell_nlp_mean"] is None else r["dwell_nlp_mean"] for r in ours])
            complete = np.array([r["n_valid"] == r["n"] for r in ours])
            color, marker = styles[init]
            label = "best over guesses" if init == "best" else init
            width = 2.2 if init == "best" else 1.2
            axes[0, col].plot(beta, dwell, "-", color=color, lw=width, label=label, zorder=3 if init == "best" else 2)
            axes[0, col].plot(beta[complete], dwell[complete], marker, color=color, ls="none")
            axes[0, col].plot(beta[~complete], dwell[~complete], marker, color=color, ls="none", mfc="none")
            if init != "best":
                axes[1, col].plot(
                    beta,
                    [np.nan if r["mean_iterations"] is None else r["mean_iterations"] for r in ours],
                    marker + "-",
                    color=color,
                    lw=1.2,
                    label=init,
                )
        axes[0, col].set_title(f"{task.capitalize()} (IPOPT, {rows[0]['n']} starts)")
        axes[0, col].set_ylabel("mean NLP stable dwell (s)")
        axes[0, col].set_ylim(bottom=0)
        axes[1, col].set_ylabel("mean IPOPT iterations")
        axes[1, col].set_yscale("log")
        axes[1, col].set_xlabel("velocity weight beta")
        for ax in axes[:, col]:
            ax.set_xscale("symlog", linthresh=0.01)
            ax.set_xlim(-0.002, 1.5 * max(r["beta"] for r in rows) + 0.01)  # no negative betas
            ax.grid(alpha=0.3)
        axes[0, col].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_cli(Args, argv, description=__doc__.split("\n\n")[0])
    args = replace(args, out_dir=real_path(args.out_dir))  # one form of the folder, for every check and write
    try:
        validate(args)
        records = open_out_dir(args)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    if not args.report_only:
        records = run_sweep(args, records)
    summary = write_report(records, args.out_dir)
    for task, rows in summary.items():
        best = [r for r in rows if r["init"] == "best"]
        print(
            f"{task}: best-over-guesses mean NLP dwell per beta (s, valid/starts): "
            + ", ".join(
                f"{r['beta']:g}: {'-' if r['dwell_nlp_mean'] is None else format(r['dwell_nlp_mean'], '.2f')}"
                f" ({r['n_valid']}/{r['n']})"
                for r in best
            )
        )
    print(f"wrote {args.out_dir} ({time.perf_counter() - start:.0f} s this sitting)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
