"""rsl_rl's PPO (the paper's library, rsl-rl-lib 5.5.1: requirements-peers.txt) on a registered task, CleanRL style.

  python benchmarks/peers/rsl_rl_ppo.py --task cartpole --beta 0 --seed 0
  python benchmarks/peers/rsl_rl_ppo.py --task pendubot --beta 1 --seed 2 --torch-threads 1 --sim-threads 1

rsl_rl's OnPolicyRunner and PPO train on the project's batched env (gym.make_vec of stabilize_envs: StabilizeVecEnv)
through a small adapter to rsl_rl 5's VecEnv (TensorDict observations, time-out flags in extras), with the CPU
preset of ppo_stabilize.py (Tables 5-6 scaled to 2 cores; docs/peers.md maps every setting). At ppo_stabilize.py's
cadence (iteration 0, every checkpoint_interval, the last) the deterministic policy (the actor's mean) is scored by
eq. 7 on the selection bank (eval.jsonl); summary.json has the reported statistics, those checkpoints on the test
bank, steps per second and provenance. Records go to --out-dir (default runs/peers/rsl_rl/<run>) only."""

import dataclasses
import importlib.metadata
import os
import sys
import time
from dataclasses import dataclass
from typing import Optional, Tuple

import gymnasium as gym
import torch

import stabilize_envs
from benchmarks.peers import common
from stabilize_utils.cli import parse_cli, refuse

LIBRARY = "rsl-rl-lib"


@dataclass
class Args(common.PeerArgs):
    seed: int = 0
    """seed of torch (networks, sampling, minibatches) and of the training envs' initial states"""
    iterations: Optional[int] = None
    """PPO iterations (None: the task's CPU preset, e.g. cartpole 200)"""
    num_steps: Optional[int] = None
    """rollout steps per environment per iteration (None: the CPU preset's 600)"""
    hidden: Optional[Tuple[int, ...]] = None
    """hidden widths of the actor and of the critic (None: the preset's, 64 64)"""
    learning_rate: Optional[float] = None
    """initial Adam learning rate, then rsl_rl's adaptive KL schedule (None: the preset's 1e-3)"""
    desired_kl: Optional[float] = None
    """target KL of the adaptive schedule (None: the preset's 0.01)"""
    init_std: Optional[float] = None
    """initial action std, 'scalar' type, learned (None: the preset's 0.7)"""
    entropy_coef: Optional[float] = None
    """entropy coefficient (None: the preset's, 0.005; quadcopter and humanoid 0)"""
    out_dir: Optional[str] = None
    """folder of the records (eval.jsonl, summary.json, config.json, the final model); default
    runs/peers/rsl_rl/<task>__beta<b>__cap<c>__<obs>__s<seed>"""


def import_rsl_rl():
    """rsl_rl's OnPolicyRunner and tensordict's TensorDict, imported once the command line is checked (tensordict
    takes seconds to import); RslRlVecEnv becomes a (virtual) subclass of rsl_rl's abstract VecEnv."""
    try:
        from rsl_rl.env import VecEnv
        from rsl_rl.runners import OnPolicyRunner
        from tensordict import TensorDict
    except ImportError as exc:
        refuse(f"rsl_rl is not installed ({common.error_line(exc)}): pip install -r requirements-peers.txt")
    VecEnv.register(RslRlVecEnv)
    return OnPolicyRunner, TensorDict


class RslRlVecEnv:
    """rsl_rl 5's VecEnv over the project's StabilizeVecEnv (numpy, SAME_STEP autoreset): observations as a TensorDict
    with one group 'policy' (actor and critic read it), dones = terminated | truncated, extras['time_outs'] =
    truncated (the time-out and a diverged step: rsl_rl bootstraps r += gamma V(s_t) on them, as ppo_stabilize),
    episode_length_buf the env's own episode clock (so learn(init_at_random_ep_len=True) spreads the time-outs, as
    Isaac Lab and ppo_stabilize do). action_clip: the runner's clipping (Table 5: humanoid 1.0)."""

    def __init__(self, env, tensordict, action_clip: Optional[float] = None):
        self.env, self.TensorDict, self.action_clip = env, tensordict, action_clip
        self.num_envs = env.num_envs
        self.num_actions = env.single_action_space.shape[0]
        self.max_episode_length = env.task.episode_steps
        self.device = "cpu"
        self.cfg = {"task": env.task.name}
        obs, _ = env.reset()
        self._obs = torch.from_numpy(obs)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return torch.from_numpy(self.env.episode_step)  # a view: the env's clock

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor):
        self.env.episode_step[:] = value.cpu().numpy()

    def get_observations(self):
        return self.TensorDict({"policy": self._obs}, batch_size=[self.num_envs])

    def step(self, actions: torch.Tensor):
        if self.action_clip is not None:
            actions = actions.clamp(-self.action_clip, self.action_clip)
        obs, reward, terminated, truncated, _ = self.env.step(actions.detach().cpu().numpy())
        self._obs = torch.from_numpy(obs)
        dones = torch.from_numpy(terminated | truncated)
        return self.get_observations(), torch.from_numpy(reward), dones, {"time_outs": torch.from_numpy(truncated)}

    def close(self):
        self.env.close()


def train_cfg(cfg: dict) -> dict:
    """rsl_rl 5's runner configuration of the CPU preset (Tables 5-6 semantics; docs/peers.md)."""
    actor_critic = dict(class_name="MLPModel", hidden_dims=list(cfg["hidden"]), activation=cfg["activation"])
    actor_critic.update(obs_normalization=True)  # empirical normalization, per model (rsl_rl v3+)
    distribution = dict(class_name="GaussianDistribution", init_std=cfg["init_std"], std_type="scalar")
    algorithm = dict(
        class_name="PPO",
        num_learning_epochs=cfg["epochs"],
        num_mini_batches=cfg["minibatches"],
        clip_param=cfg["clip_param"],
        gamma=cfg["gamma"],
        lam=cfg["gae_lambda"],
        value_loss_coef=cfg["value_loss_coef"],
        entropy_coef=cfg["entropy_coef"],
        learning_rate=cfg["learning_rate"],
        max_grad_norm=cfg["max_grad_norm"],
        optimizer="adam",
        use_clipped_value_loss=True,
        schedule="adaptive",
        desired_kl=cfg["desired_kl"],
        normalize_advantage_per_mini_batch=False,  # whole-batch advantage normalization
    )
    return dict(
        num_steps_per_env=cfg["num_steps"],
        save_interval=cfg["iterations"] + 1,  # no logger, so no runner checkpoints; the last model is saved below
        obs_groups={"actor": ["policy"], "critic": ["policy"]},
        algorithm=algorithm,
        actor={**actor_critic, "distribution_cfg": distribution},
        critic=actor_critic,
        check_for_nan=True,
    )


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    overrides = {f.name: getattr(args, f.name) for f in dataclasses.fields(Args) if f.default is None}
    for key in ("velocity_cap", "franka_target", "out_dir", "torch_threads", "sim_threads"):
        overrides.pop(key)
    try:
        cfg = common.resolve(args, overrides)
        out_dir = common.out_dir_for("rsl_rl", args.out_dir, cfg, args.overwrite)
        for flag in ("torch_threads", "sim_threads"):
            if getattr(args, flag) is not None and getattr(args, flag) < 1:
                raise common.ConfigError(f"--{flag.replace('_', '-')} must be >= 1, got {getattr(args, flag)}")
        torch.set_num_threads(args.torch_threads or os.cpu_count() or 1)
        torch.manual_seed(cfg["seed"])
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
    OnPolicyRunner, TensorDict = import_rsl_rl()
    version = importlib.metadata.version(LIBRARY)
    command = ["benchmarks/peers/rsl_rl_ppo.py", *(sys.argv[1:] if argv is None else argv)]
    records = common.Records(out_dir, cfg, LIBRARY, version, command)
    vec_env = RslRlVecEnv(env, TensorDict, cfg["action_clip"])
    runner = OnPolicyRunner(vec_env, train_cfg(cfg), log_dir=None, device="cpu")
    for first, last in common.chunks(cfg["iterations"], cfg["checkpoint_interval"]):
        runner.current_learning_iteration = first  # learn() numbers its iterations from here
        started = time.time()
        runner.learn(last - first + 1, init_at_random_ep_len=first == 0)
        records.train_s += time.time() - started
        policy = runner.alg.get_policy().as_jit().eval()  # a copy: normalizer + actor MLP, the mean (no sampling)
        row = records.evaluate(last, policy, args.sim_threads)
        print(f"iteration {last}: success {row['success_rate']:.3f}, dwell {row['dwell']:.2f} s "
              f"(lr {runner.alg.learning_rate:.2e})", flush=True)  # fmt: skip
    runner.current_learning_iteration = cfg["iterations"] - 1
    runner.save(os.path.join(out_dir, f"model_{cfg['iterations'] - 1}.pt"))
    vec_env.close()
    summary = records.finish(args.sim_threads, {"final_learning_rate": runner.alg.learning_rate})
    common.print_summary(summary, out_dir)
    return 0


if __name__ == "__main__":
    sys.exit(main())
