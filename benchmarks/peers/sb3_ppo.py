"""Stable-Baselines3's PPO (requirements-peers.txt) on a registered task, CleanRL style.

  python benchmarks/peers/sb3_ppo.py --task cartpole --beta 0 --seed 0
  python benchmarks/peers/sb3_ppo.py --task pendubot --beta 1 --seed 2 --torch-threads 1 --sim-threads 1

SB3's PPO trains on the project's batched env (gym.make_vec of stabilize_envs: StabilizeVecEnv) through a small
adapter to SB3's VecEnv (one batched MuJoCo call per step, as ppo_stabilize.py, so the speed is comparable), inside
SB3's VecNormalize for the observations (rsl_rl's empirical normalization has no SB3 counterpart in the policy),
with the CPU preset of ppo_stabilize.py where SB3 has the setting (docs/peers.md: what maps, what SB3 lacks: the
adaptive KL learning rate above all). At ppo_stabilize.py's cadence (iteration 0, every checkpoint_interval, the
last) the deterministic policy (the Gaussian mean, on VecNormalize's statistics of that moment) is scored by eq. 7
on the selection bank (eval.jsonl); summary.json has the reported statistics, those checkpoints on the test bank,
steps per second and provenance. Records go to --out-dir (default runs/peers/sb3/<run>) only."""

import copy
import dataclasses
import importlib.metadata
import math
import os
import sys
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import gymnasium as gym
import numpy as np
import torch

import stabilize_envs
from benchmarks.peers import common
from ppo_stabilize import ACTIVATIONS
from stabilize_utils.cli import parse_cli, refuse

try:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv, VecNormalize
except ImportError:  # reported by main() as one line; the module stays importable for --help and the tests
    PPO = VecNormalize = None
    VecEnv = object

LIBRARY = "stable-baselines3"


@dataclass
class Args(common.PeerArgs):
    seed: int = 0
    """seed of SB3 (torch, numpy: networks, sampling, minibatches) and of the training envs' initial states"""
    iterations: Optional[int] = None
    """PPO iterations, each num_envs x num_steps env steps (None: the task's CPU preset, e.g. cartpole 200)"""
    num_steps: Optional[int] = None
    """rollout steps per environment per iteration, SB3's n_steps (None: the CPU preset's 600)"""
    hidden: Optional[Tuple[int, ...]] = None
    """hidden widths of the actor and of the critic, separate networks (None: the preset's, 64 64)"""
    learning_rate: Optional[float] = None
    """Adam learning rate, constant: SB3 has no adaptive KL schedule (None: the preset's initial 1e-3)"""
    init_std: Optional[float] = None
    """initial action std, SB3's log_std_init = log(init_std), learned (None: the preset's 0.7)"""
    entropy_coef: Optional[float] = None
    """entropy coefficient, SB3's ent_coef (None: the preset's, 0.005; quadcopter and humanoid 0)"""
    target_kl: Optional[float] = None
    """SB3's target_kl: stop an update's epochs once the approximate KL exceeds 1.5 x this (None: off; it is not
    rsl_rl's adaptive learning rate)"""
    ortho_init: bool = False
    """SB3's orthogonal initialization (its default True); False: PyTorch's default init, as rsl_rl's MLPs"""
    out_dir: Optional[str] = None
    """folder of the records (eval.jsonl, summary.json, config.json, the final model); default
    runs/peers/sb3/<task>__beta<b>__cap<c>__<obs>__s<seed>"""


class SB3VecEnv(VecEnv):
    """SB3's VecEnv over the project's StabilizeVecEnv (numpy, SAME_STEP autoreset): step returns (obs, reward,
    done = terminated | truncated, infos); a finished env's infos[i] has its last observation as
    'terminal_observation' and 'TimeLimit.truncated' for a time-out or a diverged step (SB3 bootstraps
    r += gamma V(s_T) on them). reset() reseeds the initial states with SB3's seed and spreads the episode clocks
    over [0, 600), as Isaac Lab's init_at_random_ep_len and ppo_stabilize.py do."""

    def __init__(self, env):
        self.env, self._actions = env, None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self):
        obs, _ = self.env.reset(seed=self._seeds[0])  # SB3's seed (PPO(seed=...)), or None: the generator goes on
        self.env.randomize_episode_clock()
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray):
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i] = {"terminal_observation": info["final_obs"][i], "TimeLimit.truncated": bool(truncated[i])}
        return obs, reward, dones, infos

    def close(self):
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self.env, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


class PolicySnapshot:
    """The deterministic policy of one moment: a copy of SB3's policy and of VecNormalize's statistics; numpy
    observations [N, obs_dim] -> actions [N, act_dim] (predict(deterministic=True): the mean, clipped to [-1, 1])."""

    def __init__(self, model, venv):
        # a fresh policy with the trained weights (deepcopy fails on the policy's cached distribution tensors)
        self.policy = model.policy_class(model.observation_space, model.action_space, model.lr_schedule,
                                         **model.policy_kwargs)  # fmt: skip
        self.policy.load_state_dict(model.policy.state_dict())
        self.policy.set_training_mode(False)
        self.rms, self.epsilon, self.clip = copy.deepcopy(venv.obs_rms), venv.epsilon, venv.clip_obs

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.clip((obs - self.rms.mean) / np.sqrt(self.rms.var + self.epsilon), -self.clip, self.clip)
        return self.policy.predict(x.astype(np.float32), deterministic=True)[0]


def make_model(cfg: dict, venv, args: Args):
    """SB3's PPO with the CPU preset's settings where SB3 has them (docs/peers.md)."""
    policy_kwargs = dict(
        net_arch=dict(pi=list(cfg["hidden"]), vf=list(cfg["hidden"])),
        activation_fn=ACTIVATIONS[cfg["activation"]],
        log_std_init=math.log(cfg["init_std"]),
        ortho_init=args.ortho_init,
    )
    return PPO(
        "MlpPolicy",
        venv,
        learning_rate=cfg["learning_rate"],
        n_steps=cfg["num_steps"],
        batch_size=cfg["num_steps"] * cfg["num_envs"] // cfg["minibatches"],
        n_epochs=cfg["epochs"],
        gamma=cfg["gamma"],
        gae_lambda=cfg["gae_lambda"],
        clip_range=cfg["clip_param"],
        clip_range_vf=cfg["clip_param"],
        normalize_advantage=True,
        ent_coef=cfg["entropy_coef"],
        vf_coef=cfg["value_loss_coef"],
        max_grad_norm=cfg["max_grad_norm"],
        target_kl=cfg["target_kl"],
        policy_kwargs=policy_kwargs,
        seed=cfg["seed"],
        device="cpu",
        verbose=0,
    )


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    if PPO is None:
        refuse("stable-baselines3 is not installed: pip install -r requirements-peers.txt")
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(Args) if f.default is None}
    for key in ("velocity_cap", "franka_target", "out_dir", "torch_threads", "sim_threads", "target_kl"):
        overrides.pop(key)
    try:
        cfg = common.resolve(args, overrides)
        cfg.pop("desired_kl")  # no adaptive schedule in SB3
        cfg.update(target_kl=args.target_kl, ortho_init=args.ortho_init)
        if args.target_kl is not None and not args.target_kl > 0:
            raise common.ConfigError(f"--target-kl must be > 0 (or None: off), got {args.target_kl}")
        if cfg["num_steps"] * cfg["num_envs"] // cfg["minibatches"] < 2:
            raise common.ConfigError("--num-envs x --num-steps must be at least 8: SB3 needs minibatches of 2 or more")
        out_dir = common.out_dir_for("sb3", args.out_dir, cfg, args.overwrite)
        for flag in ("torch_threads", "sim_threads"):
            if getattr(args, flag) is not None and getattr(args, flag) < 1:
                raise common.ConfigError(f"--{flag.replace('_', '-')} must be >= 1, got {getattr(args, flag)}")
        torch.set_num_threads(args.torch_threads or os.cpu_count() or 1)
        env = gym.make_vec(
            stabilize_envs.ENV_IDS[cfg["task"]],
            num_envs=cfg["num_envs"],
            beta=cfg["beta"],
            velocity_cap=cfg["velocity_cap"],
            obs=cfg["obs"],
            franka_target=cfg.get("franka_target"),
            seed=cfg["seed"],
            sim_threads=args.sim_threads,
            gamma=cfg["gamma"],
        )
    except (common.ConfigError, ValueError) as exc:
        refuse(common.error_line(exc))
    version = importlib.metadata.version(LIBRARY)
    command = ["benchmarks/peers/sb3_ppo.py", *(sys.argv[1:] if argv is None else argv)]
    records = common.Records(out_dir, cfg, LIBRARY, version, command)
    # observation normalization: SB3's VecNormalize, updated on every observation the env returns (no clipping, as
    # rsl_rl's normalizer; SB3's default clips at 10); rewards are not normalized (rsl_rl and ppo_stabilize do not)
    venv = VecNormalize(SB3VecEnv(env), norm_obs=True, norm_reward=False, clip_obs=np.inf, gamma=cfg["gamma"])
    model = make_model(cfg, venv, args)
    batch = cfg["num_envs"] * cfg["num_steps"]
    for first, last in common.chunks(cfg["iterations"], cfg["checkpoint_interval"]):
        started = time.time()
        model.learn((last - first + 1) * batch, reset_num_timesteps=first == 0)  # whole iterations: n_steps each
        records.train_s += time.time() - started
        assert model.num_timesteps == (last + 1) * batch, (model.num_timesteps, last)
        row = records.evaluate(last, PolicySnapshot(model, venv), args.sim_threads, numpy=True)
        print(f"iteration {last}: success {row['success_rate']:.3f}, dwell {row['dwell']:.2f} s", flush=True)
    model.save(os.path.join(out_dir, f"model_{cfg['iterations'] - 1}.zip"))
    venv.save(os.path.join(out_dir, "vecnormalize.pkl"))
    venv.close()
    summary = records.finish(args.sim_threads)
    common.print_summary(summary, out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
