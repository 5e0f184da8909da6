"""Why does reward clipping help? One-iteration probes (Table 2) and critic value surfaces (Fig. 5).

The paper's Section 5: at the last saved checkpoints of a run, collect one stochastic on-policy rollout with the
run's own configuration and perform one PPO update on a copy; the return targets G_t, their worst values per
trajectory and the critic's (clipped, unnormalized) value loss show how an uncapped velocity penalty inflates the
critic's regression problem, and the learned V over a 2-D slice of the state space shows its shape.

    python probe_critic.py --table2                      # Table 2 + Fig. 5 from the seed-42 runs found in runs/
    python probe_critic.py --runs runs/A runs/B          # probe (and draw) any ppo_stabilize.py run folders
    python probe_critic.py --experiment cap --table2     # Table 2 among the runs of sweep.py's cap grid

It imports ppo_stabilize.py's environment, agent, rollout and update (as CleanRL's evaluation scripts import
their training script), so a probe is exactly one more training iteration: with the run's own number of envs, the
probe of checkpoint k reproduces iteration k + 1 of the run (its env state, RNG states and optimizer are restored
from the checkpoint), on a copy; checkpoint files are only read.

Outputs in --out-dir: probes.csv (one row per probed checkpoint), table2.csv and table2.md (per run: best dwell and
the probe columns averaged over its checkpoints), critic_surfaces.png (one panel per run).
"""

import csv
import dataclasses
import glob
import json
import math
import os
import sys
from dataclasses import dataclass
from typing import List, Optional, Tuple

import numpy as np
import torch

import ppo_stabilize as ps
from stabilize_utils.arrays import PhysState, matrix_to_quat
from stabilize_utils.cli import ConfigError, committed_record_reason, parse_cli, real_path, unwritable_reason
from stabilize_utils.panda import PANDA_DEFAULT, PANDA_LIMITS, panda_hand_pose
from stabilize_utils.run_folder import atomic_write_json, other_settings_reason


@dataclass
class Args:
    runs: Tuple[str, ...] = ()
    """run folders of ppo_stabilize.py to probe (each needs config.json and checkpoints/model_<it>.pt)"""
    experiment: Optional[str] = None
    """a sweep.py experiment (beta, no-velocity, cap, completeness): probe the runs it recorded under
    --results-dir/<experiment>/ whose run folders are in --runs-dir (with --table2: look for Table 2's runs there)"""
    results_dir: str = "results"
    """where sweep.py's records are (--experiment)"""
    table2: bool = False
    """select Table 2's runs from --runs-dir: Pendubot and Franka (Full) at beta 0 raw, beta 1 raw, beta 1 capped"""
    runs_dir: str = "runs"
    """where --table2 looks for run folders (matched by their config.json)"""
    seed: int = 42
    """--table2: training seed of the runs (the paper: 42)"""
    preset: str = "cpu"
    """--table2: preset of the runs"""
    iterations: Optional[int] = None
    """--table2: iteration budget of the runs, when runs with several budgets match"""
    cap: float = 4.0
    """--table2: velocity cap c of the capped runs (eq. 3)"""
    allow_missing: bool = False
    """--table2: write the table with the runs that exist instead of refusing when some are missing"""
    checkpoints: int = 5
    """probe this many of each run's last saved checkpoints (model_<it>.pt) and average (the paper: 5)"""
    num_envs: Optional[int] = None
    """rollout envs per probe (None: the run's own, which makes a probe an exact extra training iteration)"""
    grid: int = 81
    """critic surface: points per axis"""
    surfaces: bool = True
    """draw the critic surfaces (Fig. 5)"""
    out_dir: str = "runs/probe"
    """output folder (refused when it holds records made with other settings; the committed Table 2 is
    results/probe, written with --out-dir results/probe --overwrite)"""
    overwrite: bool = False
    """replace the committed records of a folder under results/ (refused without it)"""
    sim_threads: int = 1
    """MuJoCo rollout threads"""
    torch_threads: int = 1
    """torch intra-op threads"""


# ----------------------------------------------------------------------------------------------------------------
# Runs and checkpoints
# ----------------------------------------------------------------------------------------------------------------
def load_run(run_dir: str) -> Tuple[dict, List[str], dict]:
    """(config, checkpoint paths sorted by iteration, summary or {}) of a run folder."""
    config_path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(config_path):
        raise ConfigError(f"{run_dir}: no config.json (not a ppo_stabilize.py run folder)")
    with open(config_path) as f:
        cfg = json.load(f)
    paths = glob.glob(os.path.join(run_dir, "checkpoints", "model_*.pt"))
    paths = sorted(paths, key=lambda p: int(os.path.basename(p)[len("model_") : -len(".pt")]))
    if not paths:
        raise ConfigError(f"{run_dir}: no checkpoints/model_<it>.pt")
    summary = {}
    if os.path.isfile(os.path.join(run_dir, "summary.json")):
        with open(os.path.join(run_dir, "summary.json")) as f:
            summary = json.load(f)
    return cfg, paths, summary


def best_dwell(run_dir: str, summary: dict) -> float:
    """Table 2's dwell: the best evaluation of the run (summary.json, else the best line of eval.jsonl)."""
    if summary.get("best"):
        return float(summary["best"]["dwell"])
    path = os.path.join(run_dir, "eval.jsonl")
    if not os.path.isfile(path):
        return math.nan
    with open(path) as f:
        dwells = [json.loads(line)["dwell"] for line in f if line.strip()]
    return max(dwells) if dwells else math.nan


def candidate_runs(args: Args) -> List[str]:
    """Run folders in --runs-dir with a config.json; with --experiment only those the sweep recorded."""
    runs = sorted(os.path.dirname(p) for p in glob.glob(os.path.join(args.runs_dir, "*", "config.json")))
    if args.experiment is None:
        return runs
    records = os.path.join(args.results_dir, args.experiment)
    if not os.path.isdir(records):
        raise ConfigError(f"--experiment {args.experiment}: no records in {records} (run sweep.py {args.experiment})")
    recorded = {os.path.basename(os.path.dirname(p)) for p in glob.glob(os.path.join(records, "*", "summary.json"))}
    return [r for r in runs if os.path.basename(r) in recorded]


def table2_runs(args: Args) -> Tuple[List[Tuple[str, str]], List[str]]:
    """Table 2's six (task, beta, reward) cells matched to run folders by config; returns (found, missing)."""
    cells = [
        (task, beta, cap)
        for task in ("pendubot", "franka")
        for beta, cap in ((0.0, None), (1.0, None), (1.0, args.cap))
    ]
    configs = {}
    for run_dir in candidate_runs(args):
        with open(os.path.join(run_dir, "config.json")) as f:
            configs[run_dir] = json.load(f)
    found, missing = [], []
    for task, beta, cap in cells:
        label = f"{task} beta={beta:g} {'raw' if cap is None else f'capped c={cap:g}'}"
        matches = [
            d
            for d, c in configs.items()
            if c["task"] == task
            and c["beta"] == beta
            and c["velocity_cap"] == cap
            and c["obs"] == "full"
            and c["seed"] == args.seed
            and c["preset"] == args.preset
            and c.get("franka_target", "full") == "full"
            and (args.iterations is None or c["iterations"] == args.iterations)
        ]
        if len(matches) > 1:
            raise ConfigError(
                f"{label}: several runs match ({', '.join(map(os.path.basename, matches))}); choose with --iterations"
            )
        if matches:
            found.append((label, matches[0]))
        else:
            cap_flag = "" if cap is None else f" --velocity-cap {cap:g}"
            missing.append(
                f"{label} (python ppo_stabilize.py --task {task} --beta {beta:g}{cap_flag} --seed {args.seed})"
            )
    return found, missing


# ----------------------------------------------------------------------------------------------------------------
# The probe: one on-policy rollout and one PPO update on a copy
# ----------------------------------------------------------------------------------------------------------------
def trajectory_minima(returns: np.ndarray, dones: np.ndarray) -> np.ndarray:
    """min_t G_t of every trajectory in a (T, N) rollout: each env's column is split after every done step (an
    episode end); a trajectory is one such piece, so a rollout window spanning a reset gives two."""
    minima = []
    for n in range(returns.shape[1]):
        ends = np.flatnonzero(dones[:, n]) + 1
        for piece in np.split(returns[:, n], ends):
            if piece.size:
                minima.append(piece.min())
    return np.array(minima)


def probe_checkpoint(
    ckpt_path: str, cfg: dict, num_envs: Optional[int] = None, sim_threads: int = 1
) -> Tuple[dict, dict]:
    """Table 2's columns at one checkpoint. Returns (record, details with the rollout's tensors)."""
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    if ckpt["config"]["task"] != cfg["task"] or ckpt["config"].get("franka_target") != cfg.get("franka_target"):
        raise ConfigError(f"{ckpt_path}: a checkpoint of task {ckpt['config']['task']}, but its run is {cfg['task']}")
    n_envs = num_envs or cfg["num_envs"]
    env = ps.env_for(cfg, n_envs, sim_threads, seed=cfg["seed"])
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    if ckpt["obs_dim"] != obs_dim:
        raise ConfigError(
            f"{ckpt_path}: observation size {ckpt['obs_dim']}, but the run's env ({cfg['task']}, "
            f"obs {cfg['obs']}) has {obs_dim}"
        )
    agent = ps.agent_for(cfg, obs_dim, act_dim)
    agent.load_state_dict(ckpt["agent"])
    optimizer = torch.optim.Adam(agent.parameters(), lr=ckpt["learning_rate"])
    optimizer.load_state_dict(ckpt["optimizer"])
    generator = torch.Generator()
    generator.set_state(ckpt["generator"])
    if n_envs == cfg["num_envs"]:  # exactly the run's next iteration
        env.restore(ckpt["env"])
        episode_sums = ckpt["episode_sums"].copy()
        torch.set_rng_state(ckpt["torch_rng"])
    else:
        env.reset(seed=cfg["seed"])
        env.randomize_episode_clock()
        episode_sums = np.zeros((2, n_envs))
        torch.manual_seed(cfg["seed"])
    buf = ps.rollout_storage(cfg["num_steps"], n_envs, obs_dim, act_dim, "cpu")
    obs_t = torch.as_tensor(env.observe())
    _, batch, rollout = ps.collect_rollout(agent, env, obs_t, buf, episode_sums, cfg, "cpu")
    lr, stats = ps.ppo_update(agent, optimizer, batch, cfg, ckpt["learning_rate"], generator)
    env.close()
    returns, advantages = rollout["returns"].numpy(), rollout["advantages"].numpy()
    minima = trajectory_minima(returns, rollout["dones"].numpy())
    record = dict(
        iteration=int(ckpt["iteration"]),
        mean_return_target=float(returns.mean()),
        mean_abs_min_return_target=float(np.abs(minima).mean()),
        value_loss=stats["value_loss"],
        advantage_mean=float(advantages.mean()),
        advantage_std=float(advantages.std()),
        advantage_min=float(advantages.min()),
        advantage_max=float(advantages.max()),
        kl=stats["kl"],
        clip_fraction=stats["clip_fraction"],
        policy_loss=stats["policy_loss"],
        learning_rate_after=lr,
        mean_r0=rollout["r0_sum"] / cfg["num_steps"],
        mean_e_v=rollout["e_v_sum"] / cfg["num_steps"],
    )
    return record, dict(
        buf=buf,
        returns=rollout["returns"],
        advantages=rollout["advantages"],
        batch=batch,
        last_values=rollout["last_values"],
    )


# ----------------------------------------------------------------------------------------------------------------
# Critic surfaces (Fig. 5): V over a 2-D slice through the target
# ----------------------------------------------------------------------------------------------------------------
def surface_slice(cfg: dict, grid: int):
    """(states on the grid as a PhysState, axis values x, y, axis labels, target point) for a task.
    Two-link arms: theta1 x theta2 over [-pi, pi]^2 at zero speed (target upright, 0, 0). Franka: joints 2 and 4
    over +-1 rad around a reference target q* = the default posture (its hand pose is the target pose), the other
    joints at q*, at rest (target q*)."""
    task = ps.task_of(cfg)
    if task.name in ("acrobot", "pendubot"):
        x = y = np.linspace(-np.pi, np.pi, grid)
        xx, yy = np.meshgrid(x, y)  # rows: theta2, columns: theta1
        qpos = np.stack([xx.ravel(), yy.ravel()], axis=1)
        qvel, goal = np.zeros_like(qpos), np.zeros((len(qpos), 0))
        return PhysState(qpos, qvel, np.zeros((len(qpos), 0)), goal), x, y, ("theta1 (rad)", "theta2 (rad)"), (0, 0)
    if task.name == "franka":
        q_star = PANDA_DEFAULT
        j, k = 1, 3
        x = np.linspace(max(q_star[j] - 1, PANDA_LIMITS[j, 0]), min(q_star[j] + 1, PANDA_LIMITS[j, 1]), grid)
        y = np.linspace(max(q_star[k] - 1, PANDA_LIMITS[k, 0]), min(q_star[k] + 1, PANDA_LIMITS[k, 1]), grid)
        xx, yy = np.meshgrid(x, y)
        qpos = np.tile(q_star, (xx.size, 1))
        qpos[:, j], qpos[:, k] = xx.ravel(), yy.ravel()
        pos, rot = panda_hand_pose(q_star[None])
        goal = np.tile(np.concatenate([q_star, pos[0], matrix_to_quat(rot)[0]]), (xx.size, 1))
        return (
            PhysState(qpos, np.zeros_like(qpos), np.zeros((xx.size, 0)), goal),
            x,
            y,
            ("joint 2 (rad)", "joint 4 (rad)"),
            (q_star[j], q_star[k]),
        )
    raise ConfigError(f"no critic surface is defined for task {task.name}; defined: acrobot, pendubot, franka")


@torch.no_grad()
def critic_surface(agent, cfg: dict, grid: int):
    """V(s) on the slice's grid: (values (grid, grid) with rows = y and columns = x, x, y, labels, target)."""
    states, x, y, labels, target = surface_slice(cfg, grid)
    obs = ps.task_of(cfg).observe(states, cfg["obs"] == "full").astype(np.float32)
    values = agent.value(torch.as_tensor(obs)).reshape(len(y), len(x)).numpy()
    return values, x, y, labels, target


def load_agent(ckpt_path: str, cfg: dict) -> ps.Agent:
    return ps.agent_from_checkpoint(torch.load(ckpt_path, map_location="cpu", weights_only=False), cfg)


def plot_surfaces(panels: List[dict], path: str):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, p in zip(axes[0], panels):
        mesh = ax.pcolormesh(p["x"], p["y"], p["values"], shading="auto", cmap="viridis")
        fig.colorbar(mesh, ax=ax, fraction=0.046)
        ax.plot(*p["target"], marker="*", color="red", markersize=14, markeredgecolor="white")
        ax.set_xlabel(p["labels"][0])
        ax.set_ylabel(p["labels"][1])
        ax.set_title(p["title"], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------------------------
# main: probe every run, average, write the table and the figure
# ----------------------------------------------------------------------------------------------------------------
PROBE_COLUMNS = (
    "mean_return_target",
    "mean_abs_min_return_target",
    "value_loss",
    "advantage_std",
    "kl",
    "clip_fraction",
    "mean_e_v",
)


def run_label(cfg: dict) -> str:
    reward = "raw" if cfg["velocity_cap"] is None else f"capped c={cfg['velocity_cap']:g}"
    task = cfg["task"] + (f" ({cfg['franka_target']})" if cfg.get("franka_target") else "")
    return f"{task} beta={cfg['beta']:g} {reward}"


RECORDS = ("probes.csv", "table2.csv", "table2.md", "critic_surfaces.png")
SETTINGS = "settings.json"  # the settings the folder's records were made with (settings_of)


def settings_of(args: Args) -> dict:
    """What shapes the records (every field but the output folder and the thread counts), as JSON has it."""
    skip = ("out_dir", "overwrite", "sim_threads", "torch_threads")
    return json.loads(json.dumps({k: v for k, v in dataclasses.asdict(args).items() if k not in skip}))


def recorded_settings(out_dir: str) -> Optional[dict]:
    path = os.path.join(out_dir, SETTINGS)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def write_outputs(rows: List[dict], probes: List[dict], out_dir: str):
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "probes.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(probes[0]))
        writer.writeheader()
        writer.writerows(probes)
    with open(os.path.join(out_dir, "table2.csv"), "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = [
        "| run | seed | best dwell (s) | mean G_t | mean abs(min_t G_t) | value MSE | advantage std | KL | "
        "checkpoints probed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['seed']} | {r['best_dwell']:.3f} | {r['mean_return_target']:.4g} | "
            f"{r['mean_abs_min_return_target']:.4g} | {r['value_loss']:.4g} | {r['advantage_std']:.4g} | "
            f"{r['kl']:.3g} | {r['checkpoints']} |"
        )
    with open(os.path.join(out_dir, "table2.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parse_cli(Args, argv, description=__doc__.split("\n\n")[0])
    args = dataclasses.replace(args, out_dir=real_path(args.out_dir))  # one form of the folder
    torch.set_num_threads(args.torch_threads)
    try:
        if args.checkpoints < 1 or args.grid < 2 or (args.num_envs is not None and args.num_envs < 1):
            raise ConfigError(
                f"--checkpoints {args.checkpoints} and --num-envs {args.num_envs} must be >= 1, --grid {args.grid} >= 2"
            )
        if bool(args.runs) + (args.table2 or args.experiment is not None) != 1:
            raise ConfigError("give either --runs FOLDER... or --table2 and/or --experiment NAME")
        problem = unwritable_reason(args.out_dir)
        if problem:
            raise ConfigError(
                f"--out-dir {args.out_dir}: {problem}; give a writable directory, or one that can be created"
            )
        problem = committed_record_reason(args.out_dir, RECORDS, args.overwrite)
        if problem:
            raise ConfigError(f"--out-dir {args.out_dir}: {problem} (nothing was written)")
        problem = other_settings_reason(args.out_dir, RECORDS, settings_of(args), recorded_settings(args.out_dir))
        if problem and not args.overwrite:  # --overwrite replaces the folder's records, whatever made them
            raise ConfigError(f"--out-dir {args.out_dir}: {problem}; give another --out-dir (nothing was written)")
        if args.table2:
            found, missing = table2_runs(args)
            if missing and not (args.allow_missing and found):
                raise ConfigError(f"Table 2 runs missing in {args.runs_dir}: " + "; ".join(missing))
            for label in missing:
                print(f"missing (left out): {label}")
            selected = [run_dir for _, run_dir in found]
        elif args.experiment is not None:
            selected = candidate_runs(args)
            if not selected:
                raise ConfigError(f"--experiment {args.experiment}: none of its recorded runs is in {args.runs_dir}")
        else:
            selected = list(args.runs)
        runs = [(run_dir, *load_run(run_dir)) for run_dir in selected]  # all inputs are checked before any probe
        for run_dir, cfg, _, _ in runs:  # a probe is one PPO update: its batch must split into the run's minibatches
            n_envs = args.num_envs or cfg["num_envs"]
            if n_envs * cfg["num_steps"] % cfg["minibatches"]:
                raise ConfigError(
                    f"--num-envs {args.num_envs}: {n_envs} envs x {cfg['num_steps']} steps = "
                    f"{n_envs * cfg['num_steps']} is not divisible by the {cfg['minibatches']} "
                    f"minibatches of {run_dir}; the remainder would be silently dropped"
                )
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    rows, probes, panels = [], [], []
    for run_dir, cfg, paths, summary in runs:
        label = run_label(cfg)
        records = []
        for path in paths[-args.checkpoints :]:
            try:
                record, _ = probe_checkpoint(path, cfg, args.num_envs, args.sim_threads)
            except ConfigError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2
            records.append(record)
            probes.append(dict(run=label, run_dir=run_dir, **record))
            print(
                f"{label} it {record['iteration']}: mean G {record['mean_return_target']:.4g}, "
                f"|min G| {record['mean_abs_min_return_target']:.4g}, value loss {record['value_loss']:.4g}"
            )
        row = dict(
            run=label,
            run_dir=run_dir,
            task=cfg["task"],
            beta=cfg["beta"],
            velocity_cap=cfg["velocity_cap"],
            seed=cfg["seed"],
            best_dwell=best_dwell(run_dir, summary),
            checkpoints=len(records),
            iterations=" ".join(str(r["iteration"]) for r in records),
        )
        row.update({k: float(np.mean([r[k] for r in records])) for k in PROBE_COLUMNS})
        rows.append(row)
        if args.surfaces:
            try:
                values, x, y, labels, target = critic_surface(load_agent(paths[-1], cfg), cfg, args.grid)
            except ConfigError as e:
                print(f"no surface for {label}: {e}")
                continue
            panels.append(
                dict(
                    values=values,
                    x=x,
                    y=y,
                    labels=labels,
                    target=target,
                    title=f"{label}\nV at it {records[-1]['iteration']}, best dwell {row['best_dwell']:.2f} s",
                )
            )
    table = write_outputs(rows, probes, args.out_dir)
    if panels:
        plot_surfaces(panels, os.path.join(args.out_dir, "critic_surfaces.png"))
    atomic_write_json(settings_of(args), os.path.join(args.out_dir, SETTINGS))
    print(table)
    print(f"wrote {args.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
