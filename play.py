"""play.py: replay a ppo_stabilize.py checkpoint. Prints its eq. 7 metrics on the run's selection bank and writes an
MP4 of the deterministic policy; also makes the task stills of docs/tasks.md.

    python play.py runs/<run>                                  # checkpoints/best.pt, else the latest model_<it>.pt
    python play.py runs/<run>/checkpoints/model_190.pt --num-starts 2 --out cartpole.mp4
    python play.py runs/<run> --no-video                       # the metrics only
    python play.py --stills docs/img                           # one PNG per task (docs/tasks.md); no run needed

Metrics: the checkpoint's agent is evaluated by ppo_stabilize.evaluate (deterministic policy mean, one episode from
every state of the bank ppo_stabilize.start_bank gives for the run's config.json), so the printed `eval:` line is the
line eval.jsonl recorded for the checkpoint's iteration; play.py compares the two and says whether they are identical.
The `conditions:` line splits Table 4's set C into its conditions (e.g. the humanoid's position, speed and spin):
the share of steps each one holds, counted as occupancy is (a trajectory that fell or diverged is outside from then
on). Each is at least the occupancy of C, their conjunction; the lowest names what keeps the policy out of C.
Replay runs on the CPU: a run trained with --device cuda may differ in the last digits.

Video: the first --num-starts bank states, one episode after the other, from the MJCF camera "view" (fixed for the
planar tasks and the Franka arm, following the body for the quadcopter and the humanoid), rendered headless by
mujoco.Renderer (MUJOCO_GL=egl unless set). One frame every `frame_stride(task)` control steps, about 30 frames/s
of simulated time: every 2nd step at 60 Hz (planar, humanoid: 30 fps) and 50 Hz (quadcopter: 25 fps), every step
at 30 Hz (Franka: 30 fps). A frame shows the state before a control step, from the episode's start on, so a video
has exactly
    num_starts x ceil(episode_steps / frame_stride(task)) frames   (video_frame_count: 300 per start, Franka 600)
and plays in real time. A trajectory that ends early (a humanoid fall, a divergence) holds its last state. A green
marker shows the position part of the success set where a task has a target (quadcopter and Franka: a sphere of
the success radius around the target; humanoid: the 0.35 m disc on the floor).
The default output is runs/videos/<run name>_it<iteration>.mp4 under the current folder: replaying never writes into
the run folder (an --out inside it is refused).

Exit status: 0, 2 on bad input (one line, nothing written), 1 if no OpenGL backend can render (one line).
ppo_stabilize.py's --capture-video calls record_video() below.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless OpenGL; read by mujoco when it is first imported

import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Annotated, Iterator, Optional, Tuple  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import tyro  # noqa: E402

from ppo_stabilize import (  # noqa: E402
    TASKS,
    Agent,
    Task,
    agent_from_checkpoint,
    env_for,
    evaluate,
    load_checkpoint,
    start_bank,
    task_of,
    zero_state,
)
from stabilize_utils import ASSETS  # noqa: E402
from stabilize_utils.cli import ConfigError, parse_cli, real_path, unwritable_reason  # noqa: E402
from stabilize_utils.run_folder import latest_checkpoint, recorded_evaluation  # noqa: E402

CAMERA = "view"  # the camera every assets/*.xml defines for play.py
VIDEO_FPS = 30.0  # target frame rate; the real one is control_hz / frame_stride(task)
GOAL_RGBA = (0.1, 0.8, 0.2, 0.5)  # target markers
BODY_RGBA = (0.9, 0.55, 0.2, 1.0)  # every geom but the floor
FLOOR_RGBA = (0.3, 0.32, 0.36, 1.0)
RAIL_RGBA = (0.6, 0.6, 0.6, 1.0)


@dataclass
class Args:
    run: Annotated[Optional[str], tyro.conf.Positional, tyro.conf.arg(metavar="RUN")] = None
    """run folder (runs/<run>) or one of its checkpoint files; a folder replays checkpoints/best.pt if present, else
    its latest checkpoints/model_<it>.pt"""
    num_starts: int = 4
    """the video shows the first this many states of the selection bank, one episode after the other"""
    width: int = 320
    """frame width in pixels (even)"""
    height: int = 240
    """frame height in pixels (even)"""
    out: Optional[str] = None
    """MP4 file to write (None: runs/videos/<run name>_it<iteration>.mp4 under the current folder); never inside the
    run folder"""
    video: bool = True
    """write the video (--no-video: print the metrics only)"""
    stills: Optional[str] = None
    """write one PNG per task, <task>.png, into this folder (the first state of the task's selection bank) and
    exit; takes no run"""
    sim_threads: Optional[int] = None
    """MuJoCo rollout threads of the evaluation; None = all CPU cores (the metrics do not depend on it)"""


# ----------------------------------------------------------------------------------------------------------------
# Rendering
# ----------------------------------------------------------------------------------------------------------------
def frame_stride(task: Task) -> int:
    """Control steps per video frame: the video runs at control_hz / frame_stride frames/s, about VIDEO_FPS."""
    return max(1, round(task.control_hz / VIDEO_FPS))


def video_frame_count(task: Task, num_starts: int) -> int:
    """Frames of a video of `num_starts` bank states: num_starts x ceil(episode_steps / frame_stride(task))."""
    return num_starts * -(-task.episode_steps // frame_stride(task))


def gl_problem() -> Optional[str]:
    """Why mujoco.Renderer cannot render here (None: it can), as one line."""
    try:
        with warnings.catch_warnings():  # GLFW warns on stderr before it fails
            warnings.simplefilter("ignore")
            with mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16) as renderer:
                renderer.render()
    except Exception as exc:  # the backend's own error types differ (EGL, GLFW, OSMesa)
        text = " ".join(str(exc).split()) or type(exc).__name__
        return f"no OpenGL backend can render (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {text}"
    return None


def goal_marker(task_name: str, goal: np.ndarray) -> Optional[Tuple[int, np.ndarray, np.ndarray]]:
    """(geom type, size, position) of the marker of a target: the position part of the task's success set (Table 4)."""
    if task_name == "quadcopter":  # goal = target position; d_p < 0.10 m
        return mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.10, 0, 0]), goal[:3]
    if task_name == "franka":  # goal = [q*, target position, target quaternion]; d_p < 0.05 m
        return mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.05, 0, 0]), goal[7:10]
    if task_name == "humanoid":  # goal = target xy on the floor; d_xy < 0.35 m
        return mujoco.mjtGeom.mjGEOM_CYLINDER, np.array([0.35, 0.005, 0]), np.array([goal[0], goal[1], 0.005])
    return None


def add_geom(scene: mujoco.MjvScene, kind, rgba, size=None, pos=None, connect=None, width=0.0):
    """Append a decoration (drawn only, not part of the model) to a scene: a geom at pos, or one from connect[0] to
    connect[1]."""
    if scene.ngeom >= scene.maxgeom or (connect is not None and np.allclose(connect[0], connect[1])):
        return
    geom = scene.geoms[scene.ngeom]
    scene.ngeom += 1
    if connect is None:
        mujoco.mjv_initGeom(geom, kind, size, pos, np.eye(3).ravel(), np.asarray(rgba, dtype=np.float32))
    else:
        mujoco.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, np.float32))
        mujoco.mjv_connector(geom, kind, width, np.asarray(connect[0], float), np.asarray(connect[1], float))


def render_frames(task: Task, qpos: np.ndarray, goal: np.ndarray, width: int, height: int) -> Iterator[np.ndarray]:
    """RGB frames (height, width, 3) of the configurations qpos (frames, nq) of one trajectory with target `goal`,
    from the MJCF camera CAMERA. Drawn from a fresh copy of the MJCF whose visual settings only are changed (offscreen
    buffer size, headlight, colours), plus decorations: the target marker (goal_marker), a line from the quadcopter
    to its target, the cart rail (+-2.4 m), and for the meshless Franka arm (no geoms) capsules between its joint
    frames."""
    model = mujoco.MjModel.from_xml_path(os.path.join(ASSETS, task.xml))
    model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
    model.vis.global_.offheight = max(height, model.vis.global_.offheight)
    model.vis.headlight.ambient[:] = 0.35  # the MJCFs have no lights: a brighter headlight than MuJoCo's 0.1 / 0.4
    model.vis.headlight.diffuse[:] = 0.6
    plane = model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
    model.geom_rgba[plane] = FLOOR_RGBA
    model.geom_rgba[~plane] = BODY_RGBA
    data = mujoco.MjData(model)
    marker = goal_marker(task.name, goal)
    bones = list(range(2, model.nbody)) if model.ngeom == 0 else []  # body b from its parent's frame
    line_from = model.body("body").id if task.name == "quadcopter" else None
    with mujoco.Renderer(model, height, width) as renderer:
        for q in qpos:
            data.qpos[:] = q
            mujoco.mj_forward(model, data)  # positions and the tracking cameras' centre of mass
            renderer.update_scene(data, camera=CAMERA)
            scene = renderer.scene
            if task.cart_dof is not None:
                add_geom(
                    scene, mujoco.mjtGeom.mjGEOM_CAPSULE, RAIL_RGBA, connect=([-2.4, 0.1, 0], [2.4, 0.1, 0]), width=0.01
                )
            for b in bones:
                parent = model.body_parentid[b]
                add_geom(
                    scene,
                    mujoco.mjtGeom.mjGEOM_CAPSULE,
                    BODY_RGBA,
                    connect=(data.xpos[parent], data.xpos[b]),
                    width=0.04,
                )
            if marker is not None:
                kind, size, pos = marker
                add_geom(scene, kind, GOAL_RGBA, size=size, pos=pos)
                if line_from is not None:
                    add_geom(scene, mujoco.mjtGeom.mjGEOM_LINE, GOAL_RGBA, connect=(data.xpos[line_from], pos), width=2)
            yield renderer.render()


@torch.no_grad()
def policy_configurations(cfg: dict, agent: Agent, num_starts: int) -> Tuple[np.ndarray, np.ndarray]:
    """qpos (frames per start, num_starts, nq) every frame_stride control steps of the deterministic policy from the
    first num_starts bank states, and their goals (num_starts, goal_dim). Its own environment and the fixed bank:
    no random generator of training is used."""
    task = task_of(cfg)
    starts = tuple(x[:num_starts] for x in start_bank(task, cfg["eval_bank_size"]))
    env = env_for(cfg, num_starts, sim_threads=1, sim="mujoco")  # frames need MjData: the C backend's states
    nq, stride = env.model.nq, frame_stride(task)
    device = next(agent.parameters()).device
    obs, _ = env.reset_to(*starts)
    shown = env.state[:, 1 : 1 + nq].copy()  # StabilizeVecEnv.state rows are [time, qpos, qvel, act]
    ended = np.zeros(num_starts, dtype=bool)
    frames = []
    try:
        for t in range(task.episode_steps):
            shown[~ended] = env.state[~ended, 1 : 1 + nq]  # an ended trajectory holds its last state
            if t % stride == 0:
                frames.append(shown.copy())
            action = agent.policy_mean(torch.as_tensor(obs, device=device))
            if cfg["action_clip"] is not None:
                action = action.clamp(-cfg["action_clip"], cfg["action_clip"])
            obs, _, terminated, _, info = env.step(action.cpu().numpy())
            ended |= terminated | info["diverged"]  # the env restarts such a trajectory: do not show the restart
    finally:
        env.close()
    return np.stack(frames), starts[2]


def write_mp4(path: str, frames: Iterator[np.ndarray], fps: float) -> int:
    """Write frames to an H.264 MP4 (imageio-ffmpeg's own ffmpeg binary) through a temporary file, so that `path`
    appears complete or not at all. Returns the number of frames."""
    import imageio.v2 as imageio

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path[:-4]}.tmp{os.getpid()}.mp4"  # ffmpeg picks the container from the extension
    count = 0
    try:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", macro_block_size=1, ffmpeg_log_level="error") as w:
            for frame in frames:
                w.append_data(frame)
                count += 1
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return count


def record_video(cfg: dict, agent: Agent, path: str, num_starts: int = 4, width: int = 320, height: int = 240) -> int:
    """MP4 of the deterministic policy of `agent` (a ppo_stabilize.Agent in eval mode) from the first num_starts
    states of the selection bank of `cfg` (a resolved ppo_stabilize config, as in config.json), one episode after
    the other, at control_hz / frame_stride(task) frames/s. Returns the number of frames written,
    video_frame_count(task, num_starts) = num_starts x ceil(episode_steps / frame_stride(task)).
    Uses its own environment and the fixed bank, so no random generator of training is touched. Raises RuntimeError
    (one line) if no OpenGL backend can render: mujoco must have been imported with MUJOCO_GL=egl on a headless
    machine. ValueError if path is not an .mp4 file or the bank has fewer than num_starts states."""
    task = task_of(cfg)
    if not path.endswith(".mp4") or not 1 <= num_starts <= cfg["eval_bank_size"]:
        raise ValueError(f"record_video: needs an .mp4 path and 1 <= num_starts <= {cfg['eval_bank_size']}")
    problem = gl_problem()
    if problem is not None:
        raise RuntimeError(problem)
    qpos, goals = policy_configurations(cfg, agent, num_starts)
    frames = (frame for i in range(num_starts) for frame in render_frames(task, qpos[:, i], goals[i], width, height))
    return write_mp4(path, frames, task.control_hz / frame_stride(task))


def write_stills(folder: str, width: int, height: int) -> list:
    """One PNG per task, <folder>/<task>.png: the first state of the task's selection bank from the camera."""
    import imageio.v2 as imageio

    os.makedirs(folder, exist_ok=True)
    paths = []
    for name, task in TASKS.items():
        qpos, _, goal = start_bank(task, task.eval_bank_size)
        frame = next(render_frames(task, qpos[:1], goal[0], width, height))
        paths.append(os.path.join(folder, f"{name}.png"))
        imageio.imwrite(paths[-1], frame)
    return paths


# ----------------------------------------------------------------------------------------------------------------
# Runs and checkpoints (read only)
# ----------------------------------------------------------------------------------------------------------------
def load_run(path: str) -> Tuple[str, dict, dict]:
    """(run folder, its config.json, checkpoint) of a run folder or checkpoint file; ConfigError (one line) on bad
    input. A folder gives checkpoints/best.pt if present, else its latest checkpoints/model_<it>.pt."""
    if os.path.isdir(path):
        run_dir = path
        ckpt_path = os.path.join(path, "checkpoints", "best.pt")
        if not os.path.isfile(ckpt_path):
            ckpt_path = latest_checkpoint(path)
        if ckpt_path is None:
            raise ConfigError(f"{path}: no checkpoints/best.pt or checkpoints/model_<it>.pt in that folder")
    elif os.path.isfile(path):
        ckpt_path = path
        run_dir = os.path.dirname(os.path.dirname(os.path.abspath(path)))  # <run>/checkpoints/<file>.pt
    else:
        raise ConfigError(f"{path}: no such run folder or checkpoint file")
    config_path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(config_path):
        raise ConfigError(
            f"{path}: no config.json in {run_dir} (a ppo_stabilize.py run folder has config.json and checkpoints/)"
        )
    try:
        with open(config_path) as f:
            cfg = json.load(f)
        task_of(cfg)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"{config_path}: not a ppo_stabilize.py run config ({type(exc).__name__})") from None
    ckpt = load_checkpoint(ckpt_path, cfg, flag="checkpoint")  # --resume's rule: only iterations may differ
    return run_dir, cfg, ckpt


def make_agent(cfg: dict, ckpt: dict) -> Agent:
    """The checkpoint's agent, on the CPU, in eval mode."""
    return agent_from_checkpoint(ckpt, cfg)


def condition_names(task: Task) -> Tuple[str, ...]:
    """The names of Table 4's conditions of a task (the keys of task.conditions), read off one all-zero state."""
    s = zero_state(task)
    with np.errstate(all="ignore"):  # a zero quaternion: only the names are used
        return tuple(task.conditions(s, task.features(s)))


def inside(path: str, folder: str) -> bool:
    path, folder = os.path.realpath(path), os.path.realpath(folder)
    return os.path.commonpath([path, folder]) == folder


def check_args(args: Args):
    """ConfigError (one line) for flags that are bad whatever the run."""
    if (args.run is None) == (args.stills is None):
        raise ConfigError("give a run folder or checkpoint file to replay, or --stills FOLDER (not both)")
    for name in ("width", "height"):
        value = getattr(args, name)
        if value < 16 or value % 2:
            raise ConfigError(f"--{name} must be an even number >= 16 (H.264 frames), got {value}")
    if args.num_starts < 1:
        raise ConfigError(f"--num-starts must be >= 1, got {args.num_starts}")
    if args.sim_threads is not None and args.sim_threads < 1:
        raise ConfigError(f"--sim-threads must be >= 1, got {args.sim_threads}")
    if args.out is not None and not args.video:
        raise ConfigError("--out names the video, which --no-video turns off")
    if args.out is not None and not args.out.endswith(".mp4"):
        raise ConfigError(f"--out must be an .mp4 file, got {args.out}")
    if args.stills is not None:
        problem = unwritable_reason(args.stills)
        if problem:
            raise ConfigError(f"--stills {args.stills}: {problem}")


def main(argv=None) -> int:
    args = parse_cli(Args, argv)
    args = dataclasses.replace(args, run=real_path(args.run), stills=real_path(args.stills))  # one form of each path
    try:
        check_args(args)
        if args.stills is None:
            run_dir, cfg, ckpt = load_run(args.run)
            if args.num_starts > cfg["eval_bank_size"]:
                raise ConfigError(f"--num-starts {args.num_starts}: the run's bank has {cfg['eval_bank_size']} states")
            run_name = os.path.basename(os.path.abspath(run_dir))
            out = real_path(args.out or os.path.join("runs", "videos", f"{run_name}_it{ckpt['iteration']}.mp4"))
            if args.video:
                if inside(out, run_dir):
                    raise ConfigError(f"--out {out}: inside the run folder, which replaying never modifies")
                if os.path.isdir(out):
                    raise ConfigError(f"--out {out}: is a directory")
                problem = unwritable_reason(os.path.dirname(os.path.abspath(out)))
                if problem:
                    raise ConfigError(f"--out {out}: {problem}")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.stills is not None or args.video:
        problem = gl_problem()
        if problem is not None:
            print(f"error: {problem}", file=sys.stderr)
            return 1
    if args.stills is not None:
        for path in write_stills(args.stills, args.width, args.height):
            print(path)
        return 0

    task = task_of(cfg)
    agent = make_agent(cfg, ckpt)
    torch.set_num_threads(os.cpu_count() or 1)  # as ppo_stabilize.py's default --torch-threads
    names = condition_names(task)
    every_condition = dataclasses.replace(task, reported_conditions=names)  # the same trajectories, C split
    # as train()'s eval_env (a warp run's: on Warp's CPU)
    env = env_for(cfg, cfg["eval_bank_size"], args.sim_threads, task=every_condition)
    metrics = evaluate(agent, env, start_bank(task, cfg["eval_bank_size"]), torch.device("cpu"), cfg["action_clip"])
    env.close()
    conditions = {name: metrics[name] for name in names}
    metrics = {k: v for k, v in metrics.items() if k not in names or k in task.reported_conditions}
    metrics.update(iteration=ckpt["iteration"], env_steps=ckpt["env_steps"], wall_s=ckpt["wall_s"])
    print(
        f"{run_name} iteration {ckpt['iteration']} ({os.path.relpath(ckpt['path'], run_dir)}), deterministic policy "
        f"on the {cfg['eval_bank_size']}-state bank: success rate {metrics['success_rate']:.3f}, "
        f"dwell {metrics['dwell']:.2f} s, occupancy {metrics['occupancy']:.3f}"
    )
    print("eval: " + json.dumps(metrics))
    print("conditions: " + json.dumps(conditions))
    recorded = recorded_evaluation(run_dir, ckpt["iteration"])
    if recorded is None:
        print(f"eval.jsonl: no line for iteration {ckpt['iteration']}")
    elif recorded == metrics:
        print(f"eval.jsonl, iteration {ckpt['iteration']}: identical")
    else:
        differing = sorted(k for k in set(recorded) | set(metrics) if recorded.get(k) != metrics.get(k))
        print(f"eval.jsonl, iteration {ckpt['iteration']}: differs in {', '.join(differing)}")
    if args.video:
        count = record_video(cfg, agent, out, args.num_starts, args.width, args.height)
        print(f"video: {out} ({count} frames, {task.control_hz / frame_stride(task):g} frames/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
