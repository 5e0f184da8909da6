"""Exact resume: what a training checkpoint holds besides the networks (the loop's counters, the optimizer, every RNG,
the env's physics state), how a run continues from one, and the check that a checkpoint belongs to the experiment it
is loaded for. How a run starts afresh is the experiment's (ppo_stabilize.train)."""

import dataclasses
import os
from typing import List, Optional

import numpy as np
import torch

from stabilize_utils.cli import ConfigError
from stabilize_utils.run_folder import (
    latest_checkpoint,
    read_evaluations,
    set_aside_later_checkpoints,
    truncate_log,
)

RUN_LOGS = ("metrics.csv", "eval.jsonl")  # the logs a resume truncates to its checkpoint's iteration
# what a resume may change: the budget, and the backend (both hold the same physics state, float32 on warp)
MAY_CHANGE = ("iterations", "sim")


def load_checkpoint(path: str, cfg: dict, obs_dim: int, flag: str = "--resume"):
    """Load a checkpoint (a file, or a run folder's latest) and check it belongs to the same experiment: the same
    task, observation size `obs_dim` and config except MAY_CHANGE. ConfigError otherwise, its message starting
    with `flag` and the path."""
    if os.path.isdir(path):
        found = latest_checkpoint(path)
        if found is None:
            raise ConfigError(f"{flag} {path}: no checkpoints/model_*.pt in that folder")
        path = found
    if not os.path.isfile(path):
        raise ConfigError(f"{flag} {path}: no such checkpoint file or run folder")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        saved = ckpt["config"]
    except Exception as exc:  # a foreign or truncated file
        raise ConfigError(f"{flag} {path}: not a ppo_stabilize checkpoint ({type(exc).__name__})") from None
    if saved["task"] != cfg["task"]:
        raise ConfigError(f"{flag} {path}: checkpoint is for task {saved['task']!r}, not {cfg['task']!r}")
    if ckpt["obs_dim"] != obs_dim:
        raise ConfigError(
            f"{flag} {path}: checkpoint observation size {ckpt['obs_dim']} (obs={saved['obs']!r}) "
            f"does not match {obs_dim} (obs={cfg['obs']!r})"
        )
    # both configs' keys: a flag absent unless set (--speed-limit, --cart-damping) must match too
    differing = sorted(k for k in set(saved) | set(cfg) if k not in MAY_CHANGE and saved.get(k) != cfg.get(k))
    if differing:
        raise ConfigError(
            f"{flag} {path}: config differs from the checkpoint's in {', '.join(differing)} "
            f"(only {' and '.join('--' + k for k in MAY_CHANGE)} may change when resuming)"
        )
    ckpt["path"] = os.path.realpath(path)  # one form of the path, whatever form was given (relative, symlink)
    return ckpt


@dataclasses.dataclass
class LoopState:
    """The training loop's counters besides networks, optimizer and env: what a checkpoint saves with them."""

    learning_rate: float
    iteration: int = -1  # the last finished iteration
    best: Optional[dict] = None  # the best evaluation up to this iteration (is_better_evaluation)
    wall_s: float = 0.0  # wall-clock before this process started (a resumed run's earlier stretches)
    env_steps: int = 0
    returns_window: List[float] = dataclasses.field(default_factory=list)  # the last 100 finished episodes' returns
    episode_sums: Optional[np.ndarray] = None  # (2, N): each env's running return and r0 sum of its current episode
    last_eval: Optional[dict] = None
    evaluations: List[dict] = dataclasses.field(default_factory=list)


def checkpoint_state(agent, optimizer, generator, env, device, cfg, loop: LoopState, wall_s: float) -> dict:
    """Everything a resume needs to continue exactly: networks, optimizer, learning rate, the env's physics state
    and RNG, torch's RNGs (sampling, minibatch order), the episode bookkeeping and the best evaluation up to this
    iteration."""
    return dict(
        agent=agent.state_dict(),
        optimizer=optimizer.state_dict(),
        learning_rate=loop.learning_rate,
        iteration=loop.iteration,
        config=dict(cfg),  # its JSON form (a Config or a dict)
        obs_dim=env.single_observation_space.shape[0],
        best=loop.best,
        wall_s=wall_s,
        env_steps=loop.env_steps,
        returns_window=loop.returns_window,
        episode_sums=loop.episode_sums.copy(),
        generator=generator.get_state(),
        torch_rng=torch.get_rng_state(),
        env=env.snapshot(),
        eval=loop.last_eval,
        cuda_rng=torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
    )


def clear_run_logs(run_dir: str):
    """A fresh start's folder: no metrics.csv or eval.jsonl of an earlier attempt that left no checkpoint."""
    for name in RUN_LOGS:
        if os.path.exists(os.path.join(run_dir, name)):
            os.remove(os.path.join(run_dir, name))


def resume_from(run_dir: str, ckpt: dict, agent, optimizer, generator, env, device):
    """The inverse of checkpoint_state: networks, optimizer, RNGs and the env's physics state restored, the logs
    truncated to the checkpoint's iteration and later checkpoints set aside (a finished run's summary.json is set
    aside once it trains on, run_log.RunLog). Returns the loop state and the env's observation."""
    agent.load_state_dict(ckpt["agent"])
    optimizer.load_state_dict(ckpt["optimizer"])
    generator.set_state(ckpt["generator"])
    torch.set_rng_state(ckpt["torch_rng"])
    if device.type == "cuda" and ckpt.get("cuda_rng") is not None:
        torch.cuda.set_rng_state(ckpt["cuda_rng"], device)
    env.restore(ckpt["env"])
    obs = env.observe()
    for name in RUN_LOGS:
        truncate_log(os.path.join(run_dir, name), ckpt["iteration"])
    set_aside_later_checkpoints(run_dir, ckpt)
    print(f"resuming {run_dir} from iteration {ckpt['iteration']} ({ckpt['path']})")
    loop = LoopState(
        ckpt["learning_rate"], ckpt["iteration"], ckpt["best"], ckpt["wall_s"], ckpt["env_steps"],
        ckpt["returns_window"], ckpt["episode_sums"], ckpt["eval"], read_evaluations(run_dir),
    )  # fmt: skip
    return loop, obs
