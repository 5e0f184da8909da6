# stabilize_envs.py: the seven stabilization tasks of ppo_stabilize.py as registered gymnasium environments, and
# eq. 7 (success rate, dwell, occupancy) for any deterministic policy.
#
#   import gymnasium as gym, stabilize_envs
#   envs = gym.make_vec("ZerothOrder/Cartpole-v0", num_envs=64, beta=0.1)   # ppo_stabilize's StabilizeVecEnv
#   env = gym.make("stabilize_envs:ZerothOrder/Cartpole-v0")                # one env, gymnasium's Env API
#   stabilize_envs.score_policy(my_policy, "cartpole", bank="test")         # eq. 7 on the held-out test bank
#
# Everything here is a thin layer over ppo_stabilize.py (the task table, the batched env, the banks and evaluate):
# the rewards, spaces and success predicates are its, unchanged. docs/gym_envs.md lists the ids and their keywords.
import dataclasses
from typing import Callable, Optional

import gymnasium as gym
import numpy as np
import torch

import ppo_stabilize as ps

# one gymnasium id per row of ppo_stabilize.TASKS (Tables 1 and 4)
ENV_IDS = {
    "acrobot": "ZerothOrder/Acrobot-v0",
    "pendubot": "ZerothOrder/Pendubot-v0",
    "cartpole": "ZerothOrder/Cartpole-v0",
    "double_cartpole": "ZerothOrder/DoubleCartpole-v0",
    "quadcopter": "ZerothOrder/Quadcopter-v0",
    "franka": "ZerothOrder/FrankaReach-v0",
    "humanoid": "ZerothOrder/Humanoid-v0",
}
TASK_OF_ID = {env_id: name for name, env_id in ENV_IDS.items()}
BANK_SEEDS = {"selection": ps.SELECTION_BANK_SEED, "test": ps.TEST_BANK_SEED}  # the two banks of eq. 7
assert tuple(ENV_IDS) == tuple(ps.TASKS)


def task_name(task: str) -> str:
    """The ppo_stabilize task name of a task name or a registered id ('ZerothOrder/Cartpole-v0', also in the
    'stabilize_envs:ZerothOrder/Cartpole-v0' form); ValueError naming both kinds otherwise."""
    if task in ps.TASKS:
        return task
    env_id = task.split(":", 1)[-1]
    if env_id in TASK_OF_ID:
        return TASK_OF_ID[env_id]
    raise ValueError(
        f"unknown task {task!r}; choose a task name ({', '.join(ENV_IDS)}) or an id ({', '.join(TASK_OF_ID)})"
    )


def task_row(task: str, obs: str = "full", franka_target: Optional[str] = None) -> ps.Task:
    """The task row (ppo_stabilize.task_of) of a name or id, after checking the keywords that choose it."""
    name = task_name(task)
    if obs not in ps.OBS_MODES:
        raise ValueError(f"obs={obs!r}; choose one of: {', '.join(ps.OBS_MODES)}")
    if name != "franka" and franka_target is not None:
        raise ValueError(f"franka_target is only for franka, not {name}")
    if name == "franka" and (franka_target or "full") not in ps.FRANKA_TARGETS:
        raise ValueError(f"franka_target={franka_target!r}; choose one of: {', '.join(ps.FRANKA_TARGETS)}")
    return ps.task_of({"task": name, "franka_target": franka_target or "full"})


def make_vec_env(
    task: str,
    num_envs: int = 1,
    obs: str = "full",
    beta: float = 0.0,
    velocity_cap: Optional[float] = None,
    franka_target: Optional[str] = None,
    seed: int = 0,
    sim_threads: Optional[int] = None,
    gamma: float = 0.99,
    max_episode_steps: Optional[int] = None,
    autoreset_mode: gym.vector.AutoresetMode = gym.vector.AutoresetMode.SAME_STEP,
) -> ps.StabilizeVecEnv:
    """The vector_entry_point of every id: ppo_stabilize's StabilizeVecEnv with num_envs copies (the training env).
    Reward r_beta = r0 - beta * min(e_v, velocity_cap) (Table 1, eq. 3; velocity_cap None: no cap); obs 'full' or
    'no-velocity'; franka_target 'full' (default) or 'partial' (Fig. 6), franka only; seed: the initial-state
    generator (reset(seed=...) reseeds it). A finished env resets inside step() (SAME_STEP, its last observation in
    info['final_obs']) or at the next step (autoreset_mode=NEXT_STEP). max_episode_steps: the time-out (the task's
    600 steps unless given)."""
    row = task_row(task, obs, franka_target)
    if not (beta >= 0 and np.isfinite(beta)):
        raise ValueError(f"beta must be a finite number >= 0, got {beta}")
    if velocity_cap is not None and not (velocity_cap > 0 and np.isfinite(velocity_cap)):
        raise ValueError(f"velocity_cap must be > 0 (or None for no cap), got {velocity_cap}")
    if max_episode_steps is not None and max_episode_steps != row.episode_steps:
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        row = dataclasses.replace(row, episode_steps=int(max_episode_steps))
    options = dict(seed=seed, sim_threads=sim_threads, gamma=gamma, autoreset_mode=autoreset_mode)
    return ps.StabilizeVecEnv(row, num_envs, obs, beta, velocity_cap, **options)


class StabilizeEnv(gym.Env):
    """One env of a task, gymnasium's Env API: reset(seed=...) -> (obs, info), step(a) -> (obs, reward, terminated,
    truncated, info), no autoreset. A 1-env StabilizeVecEnv inside (NEXT_STEP mode, so it never resets by itself);
    the time-out is gymnasium's TimeLimit (max_episode_steps of the registration: the task's episode length), the
    inner env's own clock is held at 0. terminated: the humanoid fell; truncated here: the physics diverged (the
    state stays the last valid one). info: r0, e_v (Table 1), success (C_t of Table 4), diverged, and Franka's
    success_parts (P_pR, P_v of Fig. 6). Keywords: as make_vec_env; seed: the generator of the first reset()."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        task: str = "cartpole",
        obs: str = "full",
        beta: float = 0.0,
        velocity_cap: Optional[float] = None,
        franka_target: Optional[str] = None,
        seed: Optional[int] = 0,
        sim_threads: Optional[int] = 1,
        gamma: float = 0.99,
    ):
        inner = dict(sim_threads=sim_threads, gamma=gamma, autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)
        self.vec = make_vec_env(task, 1, obs, beta, velocity_cap, franka_target, **inner)  # never resets by itself
        self.task, self.dt = self.vec.task, self.vec.dt
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
        self._episode_over = True

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self.vec.rng = self.np_random  # initial states ~ the task's distribution, drawn from the Env's generator
        obs, _ = self.vec.reset()
        self._episode_over = False
        return obs[0], {}

    def step(self, action):
        if self._episode_over:
            raise RuntimeError("the episode is over (or never started): call reset() before step()")
        self.vec.episode_step[:] = 0  # the time-out is TimeLimit's, not the inner env's
        obs, reward, terminated, truncated, info = self.vec.step(np.asarray(action, dtype=np.float64)[None])
        self._episode_over = bool(terminated[0] or truncated[0])
        out = {key: info[key][0].item() for key in ("r0", "e_v", "success", "diverged")}
        if "success_parts" in info:
            out["success_parts"] = {name: part[0].item() for name, part in info["success_parts"].items()}
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), out

    def close(self):
        self.vec.close()


def register_envs():
    """Register ENV_IDS (done on import); ids already registered are left as they are."""
    for name, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=f"{__name__}:StabilizeEnv",
                vector_entry_point=f"{__name__}:make_vec_env",
                max_episode_steps=ps.TASKS[name].episode_steps,
                kwargs={"task": name},
            )


register_envs()


def torch_policy(policy: Callable, numpy: Optional[bool] = None) -> Callable:
    """policy as ppo_stabilize.evaluate calls it: torch observations [N, obs_dim] -> torch actions [N, act_dim].
    numpy True: the policy takes and returns numpy arrays (float32 observations); False: torch tensors; None: torch
    for an Agent, a torch module or a method of one (agent.policy_mean), numpy otherwise."""
    if numpy is None:
        numpy = not isinstance(getattr(policy, "__self__", policy), torch.nn.Module)
    if not numpy:
        return policy

    def from_numpy(obs: torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(np.asarray(policy(obs.cpu().numpy())), device=obs.device).reshape(len(obs), -1)

    return from_numpy


def score_policy(
    policy: Callable,
    task: str,
    bank: str = "selection",
    obs: str = "full",
    franka_target: Optional[str] = None,
    bank_size: Optional[int] = None,
    action_clip: Optional[float] = None,
    numpy: Optional[bool] = None,
    device="cpu",
    sim_threads: Optional[int] = None,
) -> dict:
    """eq. 7 of a deterministic policy on a task's fixed bank of starts, by ppo_stabilize.evaluate (what training
    writes to eval.jsonl): success_rate (share of starts that ever enter the success set C of Table 4), dwell (s,
    mean longest stay in C), occupancy (share of steps in C), and the means mean_r0, mean_e_v, the count diverged
    (and Franka's P_pR, P_v; the humanoid's fell). task: a name or id; bank: 'selection' (SELECTION_BANK_SEED, the bank
    of every training evaluation) or 'test' (TEST_BANK_SEED, held out); bank_size: the task's (128; humanoid 640)
    unless given (a run's config.json: eval_bank_size); action_clip: a run's action_clip (humanoid 1.0). obs and
    franka_target as make_vec_env; beta and the cap do not enter eq. 7. numpy: see torch_policy."""
    if bank not in BANK_SEEDS:
        raise ValueError(f"bank={bank!r}; choose one of: {', '.join(BANK_SEEDS)}")
    row = task_row(task, obs, franka_target)
    size = row.eval_bank_size if bank_size is None else bank_size
    if size < 1:
        raise ValueError(f"bank_size must be >= 1, got {size}")
    env = make_vec_env(row.name, size, obs, franka_target=franka_target, sim_threads=sim_threads)
    try:
        starts = ps.start_bank(row, size, BANK_SEEDS[bank])
        return ps.evaluate(torch_policy(policy, numpy), env, starts, torch.device(device), action_clip)
    finally:
        env.close()
