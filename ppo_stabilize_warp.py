# ppo_stabilize_warp.py: the MuJoCo Warp physics backend of ppo_stabilize.py (`--sim warp`).
#
# The paper trains with 4096 environments on a GPU (Tables 5-6). This file steps all of them at once with MuJoCo Warp
# (float32, one batched model, CUDA graphs on a GPU) and keeps the whole loop on the torch device: physics state,
# observation, reward, success, autoresets and rollout storage. It holds no task formula: observations, r0, e_v,
# success and initial states come from the task object it is given (ppo_stabilize.py's task table, written for numpy
# and torch alike); it imports only stabilize_utils, and ppo_stabilize.py imports it for --sim warp.
#
#   python ppo_stabilize.py --task humanoid --preset paper --sim warp --device cuda
#   python ppo_stabilize.py --task cartpole --sim warp --device cpu --num-envs 8   # Warp's CPU device: parity tests
#
# CleanRL's variant convention (ppo_continuous_action.py beside ppo_continuous_action_isaacgym.py): the environment
# lives here, the one entry point stays ppo_stabilize.py. How it differs from the C backend: docs/ppo_stabilize.md,
# Implementation details (the warp backend).
import contextlib
import gc
import os
import time
import warnings
from typing import Optional

import gymnasium as gym
import mujoco
import numpy as np
import torch

from stabilize_utils import ASSETS
from stabilize_utils.arrays import PhysState, TorchGenerator
from stabilize_utils.cli import ConfigError

# Contact and constraint-row buffers per world (make_data's nconmax, njmax), each the model's worst case, so that no
# world ever overflows (tests/test_warp.py checks the bounds against the models and over a falling humanoid):
# planar: no contacts, at most one slider-limit row; quadcopter: a box on the floor, 4 contacts x 4 pyramid rows;
# franka: no geoms, 7 joint-limit rows; humanoid: 12 capsules x 2 + 3 spheres + 2 boxes x 4 = 35 floor contacts
# x 4 rows + 21 joint limits = 161 rows. What a run actually uses is measured by benchmarks/warp_parity.py
# (max_contacts_per_world, max_nefc_per_world over a falling humanoid; gpu_check.sh records it at 4096 worlds):
# the pools are sized to the worst case, not to that, since an overflow ends every world's episode (docs).
WARP_SIZES = dict(
    acrobot=(4, 8),
    pendubot=(4, 8),
    cartpole=(4, 8),
    double_cartpole=(4, 8),
    quadcopter=(8, 32),
    franka=(4, 16),
    humanoid=(48, 192),
)
MJMAXVAL = 1e10  # MuJoCo's mj_checkPos/Vel bound: a larger |qpos| or |qvel| is a diverged simulation


def import_warp(device: torch.device):
    """warp and mujoco_warp, initialized quietly (Warp's own notes on the CUDA driver: noise on a CPU run, and on a
    CUDA one check_device says what is missing in one line); ConfigError if they are not installed."""
    try:
        import mujoco_warp
        import warp
    except ImportError as exc:
        raise ConfigError(f"--sim warp needs mujoco-warp (pip install -r requirements.txt): {exc}") from None
    warp.config.log_level = warp.LOG_WARNING
    with silenced_stderr():
        warp.init()  # before any device lookup (device_from_torch needs Warp's runtime)
    return warp, mujoco_warp


# The driver warp-lang's CUDA build needs: Warp registers no CUDA device below its runtime's min_driver_version
# (warp/_src/context.py: the toolkit's major version .0 with minor-version compatibility, else the toolkit's own);
# warp-lang 1.20.1's wheel is built with CUDA Toolkit 13.x, and CUDA 13 drivers are the R580 branch and newer
DRIVER_BRANCH = {13: "R580", 12: "R525"}


def check_device(spec) -> torch.device:
    """--device for --sim warp: a device that torch and Warp both have, as a torch device with its index; else a
    ConfigError naming what is missing (torch without CUDA, no CUDA driver or one older than warp-lang's build
    needs, no CUDA device). Called by ppo_stabilize.main before anything is written, and by the env."""
    try:
        device = torch.device(spec)
    except RuntimeError:
        raise ConfigError(f"--device {spec!r} is not a torch device (e.g. cpu, cuda, cuda:0)") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {spec}: --sim warp runs on cpu (Warp's CPU device) or cuda")
    if device.type == "cuda" and torch.version.cuda is None:
        raise ConfigError(
            f"--device {spec}: this torch ({torch.__version__}) is built without CUDA; install torch's CUDA build "
            "(docs/ppo_stabilize.md, Usage) or use --device cpu"
        )
    wp, _ = import_warp(device)
    if device.type == "cpu":
        return device
    toolkit, driver = wp.get_cuda_toolkit_version(), wp.get_cuda_driver_version()
    if toolkit is None:
        raise ConfigError(f"--device {spec}: this warp-lang ({wp.config.version}) is built without CUDA")
    minimum = getattr(wp._src.context.runtime, "min_driver_version", None) or (toolkit[0], 0)
    branch = DRIVER_BRANCH.get(minimum[0], "its branch")
    needed = f"a CUDA {minimum[0]}.{minimum[1]} driver or newer ({branch} or newer)"
    built = f"warp-lang {wp.config.version} is built with CUDA Toolkit {toolkit[0]}.{toolkit[1]} and needs {needed}"
    if driver is None:
        raise ConfigError(f"--device {spec}: no CUDA driver found (or it failed to initialize); {built}")
    if tuple(driver) < tuple(minimum):
        raise ConfigError(f"--device {spec}: the CUDA driver is {driver[0]}.{driver[1]}, too old: {built}")
    if wp.get_cuda_device_count() == 0:
        raise ConfigError(f"--device {spec}: no CUDA device (CUDA driver {driver[0]}.{driver[1]}); use --device cpu")
    if not torch.cuda.is_available():
        raise ConfigError(
            f"--device {spec}: torch {torch.__version__} (CUDA {torch.version.cuda}) cannot use this machine's CUDA "
            f"driver {driver[0]}.{driver[1]} (torch.cuda.is_available() is False)"
        )
    count = min(wp.get_cuda_device_count(), torch.cuda.device_count())
    if (device.index or 0) >= count:
        raise ConfigError(f"--device {spec}: this machine has {count} CUDA device(s)")
    return indexed_device(device)


def indexed_device(device) -> torch.device:
    """The torch device with its index ('cuda' -> 'cuda:<current>'), so that Warp's device is unambiguous."""
    device = torch.device(device)
    if device.type == "cuda" and device.index is None:
        device = torch.device("cuda", torch.cuda.current_device())
    return device


def device_seed(seed: int) -> int:
    """The seed of the device-side autoreset stream: a stream of its own (numpy's SeedSequence spawn), so that its
    draws are not the action noise's or the minibatch order's, which torch draws from `seed` itself."""
    return int(np.random.SeedSequence(seed).spawn(1)[0].generate_state(1, np.uint64)[0] >> np.uint64(1))


def load_model(task, device: torch.device, deterministic: bool = False):  # task: a row of ppo_stabilize.TASKS
    """The task's MjModel and its MuJoCo Warp model on `device`; ConfigError if the device or MuJoCo Warp cannot run
    it. Called by ppo_stabilize.main before anything is written, and by the env. deterministic: MuJoCo Warp's
    opt.deterministic = DeterminismType.ALL (sorted contacts, canonical constraint rows, order-invariant atomic
    sums), so that the physics repeats from run to run on a GPU."""
    device = check_device(device)
    wp, mjw = import_warp(device)
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, task.xml))
    if task.cart_dof is not None:
        model.dof_damping[task.cart_dof] = task.cart_damping  # set before put_model copies the model
    if model.nsensordata or model.na:
        raise ConfigError(f"--sim warp: task {task.name}: models with sensors or activations are not supported")
    with wp.ScopedDevice(wp.device_from_torch(device)):
        try:
            warp_model = mjw.put_model(model)
        except NotImplementedError as exc:
            raise ConfigError(f"--sim warp: task {task.name}: MuJoCo Warp cannot run its model ({exc})") from None
    warp_model.opt.warn_overflow = 0  # overflows are counted by the env, not printed
    if deterministic:
        warp_model.opt.deterministic = int(mjw.DeterminismType.ALL)
    if device.type == "cuda" and not wp.is_conditional_graph_supported():
        warp_model.opt.graph_conditional = False  # CUDA < 12.4: the solver runs all its iterations
    return model, warp_model


def capture_graph(wp, device, body):
    """`body` (Warp launches only) captured as a CUDA graph on `device`, or None (run it eagerly) where Warp's
    memory pool is off: inside a capture Warp can allocate only from the pool (and raises otherwise). Garbage
    collection is suspended during the capture (as mjlab does): a collection there may run the finalizer of some
    unrelated Warp array, and its device free would then be recorded into the graph."""
    if not wp.is_mempool_enabled(device):
        print(f"warp: the CUDA memory pool is off on {device}, so the physics step runs without a CUDA graph (slower)")
        return None
    collecting = gc.isenabled()
    gc.disable()
    try:
        with wp.ScopedDevice(device), wp.ScopedCapture(device=device) as capture:
            body()
    finally:
        if collecting:
            gc.enable()
    return capture.graph


@contextlib.contextmanager
def silenced_stderr():
    """Silence file descriptor 2 (Warp writes its CUDA-driver note from native code)."""
    saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


class WarpVecEnv(gym.vector.VectorEnv):
    """ppo_stabilize.StabilizeVecEnv on MuJoCo Warp: the same constructor, VectorEnv API, divergence handling,
    speed clamps, selection bank and snapshots; torch tensors in and out, on `device`."""

    metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
    torch_arrays = True

    def __init__(
        self,
        task,  # a row of ppo_stabilize.TASKS (or a variant of one)
        num_envs: int,
        obs_mode: str = "full",
        beta: float = 0.0,
        velocity_cap: Optional[float] = None,
        seed: int = 0,
        device="cpu",
        gamma: float = 0.99,
        autoreset_mode: gym.vector.AutoresetMode = gym.vector.AutoresetMode.SAME_STEP,
        deterministic: bool = False,  # MuJoCo Warp's deterministic mode (load_model)
        compile_env: bool = False,  # the post-physics block (observation ... autoreset) through torch.compile
    ):
        if autoreset_mode not in (gym.vector.AutoresetMode.SAME_STEP, gym.vector.AutoresetMode.NEXT_STEP):
            raise ValueError(f"autoreset_mode {autoreset_mode}: SAME_STEP or NEXT_STEP")
        self.device = check_device(device)
        wp, mjw = import_warp(self.device)
        self._wp, self._mjw = wp, mjw
        self.metadata = {**self.metadata, "autoreset_mode": autoreset_mode}
        self.task, self.num_envs, self.beta, self.velocity_cap = task, num_envs, beta, velocity_cap
        self.gamma = gamma
        self.with_velocity = obs_mode == "full"
        self.model, self.warp_model = load_model(task, self.device, deterministic)
        m = self.model
        self.substeps = max(1, round(1.0 / (task.control_hz * m.opt.timestep)))
        self.dt = self.substeps * m.opt.timestep
        self.wp_device = wp.device_from_torch(self.device)
        with wp.ScopedDevice(self.wp_device):
            nconmax, njmax = WARP_SIZES[task.name]
            self.warp_data = mjw.make_data(m, nworld=num_envs, nconmax=nconmax, njmax=njmax)
        d = self.warp_data
        # torch views of Warp's arrays (zero-copy): written in place, never rebound (a CUDA graph holds the pointers)
        self.qpos, self.qvel, self.ctrl = wp.to_torch(d.qpos), wp.to_torch(d.qvel), wp.to_torch(d.ctrl)
        self.sim_time, self._overflow = wp.to_torch(d.time), wp.to_torch(d.overflow)
        buffer_bits = mjw.OverflowType
        self._buffer_bits = int(
            buffer_bits.NEFC
            | buffer_bits.NJMAX_NNZ
            | buffer_bits.BROADPHASE
            | buffer_bits.NARROWPHASE
            | buffer_bits.CCD
        )  # a full contact or constraint buffer drops constraints: that world's step is wrong (solver limits are not)
        f32 = dict(dtype=torch.float32, device=self.device)
        self.goal = torch.zeros((num_envs, task.goal_dim), **f32)
        self.sensor = torch.zeros((num_envs, 0), **f32)
        self.episode_step = torch.zeros(num_envs, dtype=torch.int64, device=self.device)
        self._next_step_reset = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        self._diverged_total = torch.zeros((), dtype=torch.int64, device=self.device)
        self.overflow_total = torch.zeros((), dtype=torch.int64, device=self.device)  # worlds x steps that overflowed
        self._ctrl_lo = torch.as_tensor(m.actuator_ctrlrange[:, 0], **f32)
        self._ctrl_hi = torch.as_tensor(m.actuator_ctrlrange[:, 1], **f32)
        self._speed_limit = None if task.speed_limit is None else torch.as_tensor(task.speed_limit, **f32)
        self.physics_s, self.physics_calls = 0.0, 0
        self.rng = np.random.default_rng(seed)  # resets by reset(seed) and the episode clock: the C backend's stream
        self.device_rng = TorchGenerator(device_seed(seed), self.device)  # autoresets in step(): no host sync
        self._graph = None
        # one step from valid states (their own generator: self.rng stays the C backend's stream) compiles, or loads
        # from Warp's kernel cache, every kernel of this model; on a GPU the step is then captured as a CUDA graph
        self._upload(np.arange(num_envs), *task.sample_initial(np.random.default_rng(0), num_envs))
        self.step_physics()
        if self.device.type == "cuda":
            self._graph = capture_graph(wp, self.wp_device, self._physics_body)
        # everything after the physics step, eager or through torch.compile (same numbers to float32 rounding;
        # dynamo warns that it traces through array-api-compat's lru_cache'd type checks, which are pure)
        self._post_physics = None
        if compile_env:
            warnings.filterwarnings("ignore", message="Dynamo detected a call to a `functools.lru_cache`")
            self._post_physics = torch.compile(self._post_physics_eager, dynamic=False)
        obs_dim = self.observe().shape[1]
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (m.nu,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)

    @property
    def diverged_total(self) -> int:
        return int(self._diverged_total)

    # --- physics ---
    def _physics_body(self):
        # rollout's convention (the C backend): each control step starts from a zero warmstart
        self.warp_data.qacc_warmstart.zero_()
        self.warp_data.overflow.zero_()
        for _ in range(self.substeps):
            self._mjw.step(self.warp_model, self.warp_data)

    def step_physics(self):
        """One control step of physics for every world (the CUDA graph on a GPU); no clamps, no resets."""
        started = time.perf_counter()
        if self._graph is not None:
            # Warp's stream is ordered with torch's default (legacy) stream; under another torch stream, launch there
            stream = torch.cuda.current_stream(self.device)
            on = None if stream == torch.cuda.default_stream(self.device) else self._wp.stream_from_torch(stream)
            self._wp.capture_launch(self._graph, stream=on)
        else:
            with self._wp.ScopedDevice(self.wp_device):
                self._physics_body()
        self.physics_s += time.perf_counter() - started
        self.physics_calls += 1

    # --- state views ---
    def physics_state(self) -> PhysState:
        """Every env's current physics state, as the task formulas take it (views of Warp's arrays)."""
        return PhysState(self.qpos, self.qvel, self.sensor, self.goal, self.ctrl)

    def observe(self) -> torch.Tensor:
        """The policy observation of every env's current state (what reset/step returned last, after autoreset)."""
        return self.task.observe(self.physics_state(), self.with_velocity).to(torch.float32)

    def _upload(self, idx: np.ndarray, qpos, qvel, goal):
        """Host (numpy) initial states into the worlds idx: time 0, at rest as given, episode clock 0."""
        f32 = dict(dtype=torch.float32, device=self.device)
        idx = torch.as_tensor(idx, device=self.device)
        self.qpos[idx], self.qvel[idx] = torch.as_tensor(qpos, **f32), torch.as_tensor(qvel, **f32)
        self.goal[idx], self.sim_time[idx], self.episode_step[idx] = torch.as_tensor(goal, **f32), 0.0, 0

    def _reset_where(self, mask: torch.Tensor):
        """New episodes for the worlds in mask, drawn on the device (every world draws; the mask picks)."""
        qpos, qvel, goal = self.task.sample_initial(self.device_rng, self.num_envs)
        column = mask[:, None]
        self.qpos.copy_(torch.where(column, qpos, self.qpos))
        self.qvel.copy_(torch.where(column, qvel, self.qvel))
        self.goal.copy_(torch.where(column, goal, self.goal))
        self.sim_time.copy_(torch.where(mask, 0.0, self.sim_time))
        self.episode_step.copy_(torch.where(mask, 0, self.episode_step))

    # --- gymnasium VectorEnv API ---
    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.rng, self.device_rng = np.random.default_rng(seed), TorchGenerator(device_seed(seed), self.device)
        self._upload(np.arange(self.num_envs), *self.task.sample_initial(self.rng, self.num_envs))
        self._next_step_reset.zero_()
        return self.observe(), {}

    def reset_to(self, qpos, qvel, goal):
        """Reset every env to given initial states (the selection bank, numpy float64: rounded to float32)."""
        self._upload(np.arange(self.num_envs), qpos, qvel, goal)
        return self.observe(), {}

    def randomize_episode_clock(self):
        """Spread episode time-outs over [0, episode_steps), as Isaac Lab's init_at_random_ep_len."""
        clock = self.rng.integers(0, self.task.episode_steps, size=self.num_envs)
        self.episode_step.copy_(torch.as_tensor(clock, device=self.device))

    def step(self, actions):
        actions = torch.as_tensor(actions, dtype=torch.float32, device=self.device).reshape(self.num_envs, -1)
        torch.clamp(actions, self._ctrl_lo, self._ctrl_hi, out=self.ctrl)  # every actuator is ctrllimited
        prev_qpos, prev_qvel = self.qpos.clone(), self.qvel.clone()
        self.step_physics()
        post = self._post_physics or self._post_physics_eager
        return post(prev_qpos, prev_qvel)

    def _post_physics_eager(self, prev_qpos, prev_qvel):
        """The step after the physics: divergence, speed clamps, observation, reward, success and autoresets."""
        task, n = self.task, self.num_envs
        # divergence (MuJoCo Warp has no mj_checkPos/Vel: emulate them) or a full contact/constraint buffer: the
        # env keeps its pre-step state, which gives this step's reward and final_obs, and is reset
        overflowed = (self._overflow & self._buffer_bits) != 0
        diverged = (
            ~torch.isfinite(self.qpos).all(1)
            | ~torch.isfinite(self.qvel).all(1)
            | (self.qpos.abs() > MJMAXVAL).any(1)
            | (self.qvel.abs() > MJMAXVAL).any(1)
            | overflowed
        )
        self.overflow_total += overflowed.sum()
        self.qpos.copy_(torch.where(diverged[:, None], prev_qpos, self.qpos))
        self.qvel.copy_(torch.where(diverged[:, None], prev_qvel, self.qvel))
        if self._speed_limit is not None:
            torch.clamp(self.qvel, -self._speed_limit, self._speed_limit, out=self.qvel)
        s = self.physics_state()
        features = task.features(s)  # once per step, for the observation, reward and success
        r0, e_v, success, parts = task.step_outcome(s, features)
        if task.terminated is not None:
            terminated = task.terminated(s) & ~diverged
        else:
            terminated = torch.zeros(n, dtype=torch.bool, device=self.device)
        self.episode_step += 1
        truncated = (self.episode_step >= task.episode_steps) | diverged
        reward = task.shaped_reward(r0, e_v, terminated, self.beta, self.velocity_cap, self.gamma)
        reward, r0, e_v = (torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0) for x in (reward, r0, e_v))
        obs = task.observation(s, features, self.with_velocity).to(torch.float32)
        info = {"r0": r0, "e_v": e_v, "success": success, "diverged": diverged}
        if parts is not None:
            info["success_parts"] = parts
        if self.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP:
            return self._next_step_autoreset(obs, reward, terminated, truncated, info)
        done = terminated | truncated
        info["final_obs"], info["_final_obs"] = obs.clone(), done  # every step (no host sync to ask whether any)
        self._reset_where(done)
        self._diverged_total += diverged.sum()
        obs = torch.where(done[:, None], self.observe(), obs)
        return obs, reward.to(torch.float32), terminated, truncated, info

    def _next_step_autoreset(self, obs, reward, terminated, truncated, info):
        """NEXT_STEP, as StabilizeVecEnv's: envs that ended at the previous step start a new episode now (reset
        observation, reward 0, not done)."""
        mask = self._next_step_reset.clone()
        self._reset_where(mask)
        obs = torch.where(mask[:, None], self.observe(), obs)
        reward, terminated, truncated = torch.where(mask, 0.0, reward), terminated & ~mask, truncated & ~mask
        for key in ("r0", "e_v"):
            info[key] = torch.where(mask, 0.0, info[key])
        for key in ("success", "diverged"):
            info[key] = info[key] & ~mask
        self._next_step_reset.copy_(terminated | truncated)
        self._diverged_total += info["diverged"].sum()
        return obs, reward.to(torch.float32), terminated, truncated, info

    def close(self, **kwargs):
        self._graph = None

    # --- snapshots: the C backend's layout (float64 [time, qpos, qvel]), so that either backend resumes either ---
    def snapshot(self) -> dict:
        state = torch.cat([self.sim_time[:, None], self.qpos, self.qvel], 1)
        return dict(
            state=state.double().cpu().numpy(),
            goal=self.goal.double().cpu().numpy(),
            sensor=np.zeros((self.num_envs, 0)),
            episode_step=self.episode_step.cpu().numpy(),
            rng=self.rng.bit_generator.state,
            diverged_total=self.diverged_total,
            device_rng=(self.device.type, self.device_rng.generator.get_state()),
        )

    def restore(self, snap: dict):
        nq, nv = self.model.nq, self.model.nv
        f32 = dict(dtype=torch.float32, device=self.device)
        state = torch.as_tensor(snap["state"], **f32)
        self.sim_time.copy_(state[:, 0])
        self.qpos.copy_(state[:, 1 : 1 + nq])
        self.qvel.copy_(state[:, 1 + nq : 1 + nq + nv])
        self.goal.copy_(torch.as_tensor(snap["goal"], **f32))
        self.episode_step.copy_(torch.as_tensor(snap["episode_step"], device=self.device))
        self.rng.bit_generator.state = snap["rng"]
        self._diverged_total.fill_(snap["diverged_total"])
        if snap.get("device_rng", (None,))[0] == self.device.type:
            self.device_rng.generator.set_state(snap["device_rng"][1])
        else:  # a C-backend snapshot, or another device's generator: seeded from the numpy stream's state
            self.device_rng = TorchGenerator(int(snap["rng"]["state"]["state"]) % 2**63, self.device)
