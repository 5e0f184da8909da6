"""What ppo_stabilize.py refuses, and how it says so: the checks of its settings, apart from the experiment (its
resolve_config only fills the config from the presets). Every refusal is a ConfigError with a one-line message that
names the flag and what is allowed (stabilize_utils.cli)."""

import math
import os

from stabilize_utils.cli import ConfigError, check_choices, check_ranges

SETTING_RANGES = (  # what check_config allows: (settings, what is allowed, test of a value; None: unset)
    ("beta", "a finite number >= 0", lambda v: v >= 0 and math.isfinite(v)),
    ("velocity_cap", "> 0 (or None for no cap)", lambda v: v is None or v > 0 and math.isfinite(v)),
    ("seed", "an integer in [0, 2**63)", lambda v: 0 <= v < 2**63),
    ("speed_limit", "> 0 rad/s (or None for the task's)", lambda v: v is None or v > 0),  # inf: no clamp
    ("cart_damping", "a finite number >= 0 N s/m", lambda v: v is None or v >= 0 and math.isfinite(v)),
    ("stop_success", "in (0, 1]", lambda v: v is None or 0 < v <= 1),
    ("stop_dwell", "a finite number >= 0 s", lambda v: v is None or v >= 0 and math.isfinite(v)),
    ("num_envs num_steps iterations checkpoint_interval eval_bank_size epochs minibatches", ">= 1", lambda v: v >= 1),
    ("learning_rate init_std clip_param max_grad_norm", "> 0", lambda v: v > 0),
    ("gamma", "in (0, 1]", lambda v: 0 < v <= 1),
    ("gae_lambda", "in [0, 1]", lambda v: 0 <= v <= 1),
    ("entropy_coef value_loss_coef", ">= 0", lambda v: v >= 0),
    ("desired_kl", "> 0 (or None for a fixed learning rate)", lambda v: v is None or v > 0),
    ("action_clip", "> 0 (or None)", lambda v: v is None or v > 0),
)


def check_arguments(settings: dict, choices: dict, tasks: dict):
    """The arguments, before the preset fills them: the choices ({name: allowed}), --run-name, and the flags that
    only some tasks take. tasks: the task table, whose rows say which tasks are planar and which have a cart."""
    check_choices(settings, choices, optional=("activation", "franka_target"))
    run_name, task = settings["run_name"], settings["task"]
    if run_name in ("", ".", "..") or "/" in (run_name or "") or os.sep in (run_name or ""):
        raise ConfigError(
            f"--run-name {run_name!r}: a run name is one folder name under --runs-dir (no '/', not '.' or '..')"
        )
    if task != "franka" and settings["franka_target"] is not None:
        raise ConfigError(f"--franka-target {settings['franka_target']} is only for --task franka, not {task}")
    planar = [t for t, row in tasks.items() if row.hinge_dofs]
    with_cart = [t for t, row in tasks.items() if row.cart_dof is not None]
    for flag, value, allowed, which in (
        ("--speed-limit", settings["speed_limit"], planar, "the planar tasks"),
        ("--cart-damping", settings["cart_damping"], with_cart, "the tasks with a cart"),
    ):
        if value is not None and task not in allowed:
            raise ConfigError(f"{flag} is only for {which} ({', '.join(allowed)}), not {task}")


def check_config(cfg: dict, fall_reward_rate: float):
    """The resolved config: the stopping rule's pair, every value in its range (SETTING_RANGES), a batch that the
    minibatches divide, the network widths, and a discount under which the task's fall reward is finite."""
    if ("stop_success" in cfg) != ("stop_dwell" in cfg):
        raise ConfigError("--stop-success and --stop-dwell go together (the rule needs both), or neither")
    check_ranges(cfg, SETTING_RANGES)
    batch = cfg["num_envs"] * cfg["num_steps"]
    if batch < cfg["minibatches"]:
        raise ConfigError(f"num_envs * num_steps = {batch} is smaller than --minibatches {cfg['minibatches']}")
    if batch % cfg["minibatches"]:
        raise ConfigError(
            f"num_envs * num_steps = {batch} is not divisible by --minibatches {cfg['minibatches']}; "
            f"rsl_rl's minibatch size batch // minibatches would silently drop the remainder"
        )
    if not cfg["hidden"] or min(cfg["hidden"]) < 1:
        raise ConfigError(f"--hidden needs one or more positive widths, got {cfg['hidden']}")
    if fall_reward_rate and cfg["gamma"] == 1:
        raise ConfigError(
            f"--gamma 1 is not allowed for {cfg['task']}: its fall reward is "
            f"{fall_reward_rate:g} / (1 - gamma); choose gamma < 1"
        )
